"""Keep MuJoCo's software OpenGL and PyTorch's Triton out of each other's way.

Mesa's llvmpipe (MuJoCo's offscreen renderer without a GPU) and Triton (pulled in by torch
on `torch.use_deterministic_algorithms`, `torch.compile`, ...) each load their own LLVM.
Loading Triton's *after* Mesa's crashes the process (segmentation fault, seen with torch
2.14.1 + Mesa 22 here); the other order works. So when the first MuJoCo GL context is made
in a process that has not loaded Triton, Triton is made unimportable for the rest of it:
torch then runs without it (as CPU builds always do), and code that really needs Triton
gets an ImportError instead of a crash. Load Triton first to keep it.
"""

from __future__ import annotations

import sys


def before_first_gl_context() -> None:
    if "triton" not in sys.modules:
        sys.modules["triton"] = None  # type: ignore[assignment]  # -> ImportError on import
