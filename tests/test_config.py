from dataclasses import dataclass, field

import pytest

from locomotion.config import ConfigError, apply_overrides, from_dict, load_config
from locomotion.env import WalkerEnvCfg
from locomotion.train import WalkerConfig


@dataclass
class Inner:
    a: int = 1
    b: list[float] = field(default_factory=lambda: [1.0])


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    name: str = "x"


def test_unknown_key_is_an_error():
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(Outer, {"inner": {"c": 3}})


def test_wrong_type_is_an_error():
    with pytest.raises(ConfigError, match="inner.a"):
        from_dict(Outer, {"inner": {"a": "three"}})
    with pytest.raises(ConfigError, match="expected an integer"):
        from_dict(Outer, {"inner": {"a": True}})


def test_int_is_accepted_as_float_and_lists_are_checked():
    cfg = from_dict(Outer, {"inner": {"b": [1, 2.5]}})
    assert cfg.inner.b == [1.0, 2.5]
    with pytest.raises(ConfigError):
        from_dict(Outer, {"inner": {"b": ["a"]}})
    # YAML 1.1 reads 1e-4 (no dot) as a string: a float field still takes it, a str field keeps it
    cfg = from_dict(Outer, apply_overrides({}, ["inner.b=[1e-4, -2E3]", "name=1e-4"]))
    assert cfg.inner.b == [1e-4, -2000.0] and cfg.name == "1e-4"
    with pytest.raises(ConfigError, match="expected a number"):
        from_dict(Outer, {"inner": {"b": ["1e"]}})


def test_overrides_parse_yaml_values():
    data = apply_overrides({}, ["inner.a=5", "name=hello"])
    cfg = from_dict(Outer, data)
    assert cfg.inner.a == 5 and cfg.name == "hello"
    with pytest.raises(ConfigError):
        apply_overrides({}, ["no_equals_sign"])


def test_shipped_walker_configs_load(tmp_path):
    for name in ("walker", "walker_quick"):
        cfg = load_config(WalkerConfig, f"configs/{name}.yaml")
        assert isinstance(cfg.env, WalkerEnvCfg)
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(WalkerConfig, "configs/walker.yaml", ["env.not_a_key=1"])
    with pytest.raises(ConfigError, match="not found"):
        load_config(WalkerConfig, tmp_path / "missing.yaml")


def test_bad_values_are_rejected():
    with pytest.raises(ConfigError, match="gait"):
        from_dict(WalkerEnvCfg, {"gait_probs": {"gallop": 1.0}})


def test_a_config_class_run_as_main_under_a_profiler_still_validates():
    """`python -m cProfile -m vla.train` runs the module as `__main__` while `sys.modules["__main__"]`
    stays the profiler's: the string annotations must still resolve (they did not, a NameError)."""
    import textwrap

    namespace = {"__name__": "__main__"}
    source = """
        from __future__ import annotations
        import dataclasses

        @dataclasses.dataclass
        class Inner:
            x: int = 1

        @dataclasses.dataclass
        class Outer:
            inner: Inner = dataclasses.field(default_factory=Inner)

            def __post_init__(self) -> None:
                pass
    """
    exec(textwrap.dedent(source), namespace)
    assert from_dict(namespace["Outer"], {"inner": {"x": 2}}).inner.x == 2
    with pytest.raises(ConfigError, match="x"):
        from_dict(namespace["Outer"], {"inner": {"x": "two"}})
