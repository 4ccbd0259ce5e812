"""Observations → models: closed-form solvers and the one refinement engine."""

from sightline.calibrate.camera import CameraCalibration, calibrate_camera, initial_model
from sightline.calibrate.engine import Block, EngineResult, Problem
from sightline.calibrate.zhang import homography, pose_from_homography, zhang_intrinsics

__all__ = ["Block", "EngineResult", "Problem", "homography", "pose_from_homography", "zhang_intrinsics",
           "CameraCalibration", "calibrate_camera", "initial_model"]
