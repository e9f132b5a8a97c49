"""Where a grasp box comes from: the one vocabulary of training, evaluation and live runs.

A policy trains on a box stored in each episode (TRAINING); a running policy gets its box
from a live source (RUNTIME), chosen by one rule (`resolve`) in `robograsp eval` and in the
app's policy runs alike; the operator may pin one (CHOICES) or leave it on "auto".
"""

from __future__ import annotations

# The stored box a policy trains on: the detector's label (`grasp_box_pred`), the
# simulator's ground truth (`grasp_box`), or the label where present, else ground truth.
TRAINING = ("pred", "gt", "auto")
# A running policy's box: the live detector, the operator's prompt, the simulator's ground
# truth (the twin only: a real robot has none), or no box (DP).
RUNTIME = ("detector", "prompt", "gt", "none")
# What an operator may choose for a live run: a runtime source, or "auto" = `resolve`.
CHOICES = ("auto", *RUNTIME)


def resolve(uses_box: bool, prompt: bool, detector: bool, ground_truth: bool) -> str:
    """The runtime source when none is pinned: no box for a policy without a box input;
    else the prompt when there is one, else the live detector when there is one, else the
    ground truth when the robot is the twin, else none."""
    if not uses_box:
        return "none"
    if prompt:
        return "prompt"
    if detector:
        return "detector"
    return "gt" if ground_truth else "none"
