"""Shared test helpers: poses, and the geometric projection of world points into a rendered camera."""

from __future__ import annotations

import math

import numpy as np

from sitl_mock.camera_model import CameraModel, rotation_matrix
from sitl_mock.geometry import quat_from_euler
from sitl_mock.vehicle import VehicleState


def state_at(position_ned_m, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, time_s=0.0) -> VehicleState:
    q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    return VehicleState(time_s, tuple(position_ned_m), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), 0.0, False)


def project_world(cam: CameraModel, state: VehicleState, points_ned: np.ndarray):
    """Pixels (N×2) and validity of NED points seen from ``state`` (the geometry the renderer must obey)."""
    r_nb = rotation_matrix(state.attitude_q)
    rel = np.asarray(points_ned, float) - np.asarray(state.position_ned_m, float)
    cam_pts = rel @ r_nb @ cam.body_from_camera  # (R_nb R_bc)ᵀ applied to each row
    return cam.project(cam_pts)


def ground_points(cam: CameraModel, state: VehicleState, pixels: np.ndarray) -> np.ndarray:
    """The ground-plane (z = 0) points the given pixels see from ``state`` (rays must point down)."""
    rays = cam.unproject(pixels) @ cam.body_from_camera.T @ rotation_matrix(state.attitude_q).T
    o = np.asarray(state.position_ned_m, float)
    t = -o[2] / rays[:, 2]
    assert (t > 0).all()
    return o + rays * t[:, None]
