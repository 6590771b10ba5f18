"""The depth methods by name, which `selftof enhance --method` and `evaluate --methods` take.

A module of names alone (no torch), so the command line can offer them as choices and stay fast.
"""

from __future__ import annotations

__all__ = ["BASELINES", "METHODS", "MODEL_METHOD"]

MODEL_METHOD = "selftof"
"""The method name of a trained model (whatever its preset)."""
BASELINES: tuple[str, ...] = ("nearest", "bilinear", "guided")
"""The classic zone upsampling methods (`selftof.evaluation.baselines`), which need no model."""
METHODS: tuple[str, ...] = (MODEL_METHOD, *BASELINES)
"""Every method: a trained model, then the classic baselines."""
