"""Stage 4: the VLA planner (QUART baseline and QUART-Online on one backbone).

from vla import load_planner
planner = load_planner("quart-online-10")
commands, info = planner.act_raw(image, instruction, proprio)
"""

import locomotion  # noqa: F401  (rendering defaults before mujoco is imported)
from vla.model import VARIANTS, VLAConfig, VLAModel
from vla.planner import Planner, PlannerError, load_planner

__all__ = ["VARIANTS", "VLAConfig", "VLAModel", "Planner", "PlannerError", "load_planner"]
