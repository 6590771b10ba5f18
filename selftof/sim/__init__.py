"""Synthetic recorded sessions with ground truth: procedural rooms, a moving camera, a VL53L5CX."""

from selftof.sim.config import (
    SIM_PRESETS,
    CameraConfig,
    MotionConfig,
    SceneConfig,
    SimConfig,
    ToFConfig,
    sim_preset,
)
from selftof.sim.session import TOPICS, SimCameraFrame, SimSession, SimSummary, simulate_session

__all__ = [
    "SIM_PRESETS",
    "TOPICS",
    "CameraConfig",
    "MotionConfig",
    "SceneConfig",
    "SimCameraFrame",
    "SimConfig",
    "SimSession",
    "SimSummary",
    "ToFConfig",
    "sim_preset",
    "simulate_session",
]
