"""Stage 3: Action Chunk Discretization (ACD), the command-chunk tokenizer.

from acd import load_tokenizer
tok = load_tokenizer(10)
tokens = tok.encode(chunks)     # [B, 10, 12] physical -> LongTensor [B, 3]
chunks = tok.decode(tokens)     # -> [B, 10, 12]
"""

import locomotion  # noqa: F401  (sets rendering defaults before mujoco is imported elsewhere)
from acd.model import ACDConfig, ACDModel
from acd.tokenizer import ACDTokenizer, TokenizerError, load_tokenizer

__all__ = ["ACDConfig", "ACDModel", "ACDTokenizer", "TokenizerError", "load_tokenizer"]
