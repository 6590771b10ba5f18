"""Synthetic recorded sessions with ground truth: procedural rooms, a moving camera, a VL53L5CX."""

from selftof.sim.config import CameraConfig, MotionConfig, SceneConfig, SimConfig, ToFConfig
from selftof.sim.session import TOPICS, SimCameraFrame, SimSession, SimSummary, simulate_session

__all__ = [
    "TOPICS",
    "CameraConfig",
    "MotionConfig",
    "SceneConfig",
    "SimCameraFrame",
    "SimConfig",
    "SimSession",
    "SimSummary",
    "ToFConfig",
    "simulate_session",
]
