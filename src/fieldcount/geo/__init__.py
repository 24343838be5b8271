"""Geometry: local frames, attitude conventions, camera model, pixel to ground."""

from .camera import (
    Camera,
    camera_poses,
    footprint_polygon,
    ground_to_pixel_homography,
    gsd_at_centre,
    gsd_at_pixels,
    pixel_to_ground,
    pixel_to_ray_enu,
    world_to_camera,
    world_to_pixel,
)
from .frames import LocalFrame, utm_crs_for
from .ground import (
    DemGround,
    FlatGround,
    GroundModel,
    ground_model,
    pixel_to_terrain,
    ray_to_ground,
)
from .rotation import body_to_enu, euler_zyx_to_matrix, matrix_to_euler_zyx, mount_to_body
from .uncertainty import ErrorBudget, ground_sigma_m

__all__ = [
    "Camera",
    "DemGround",
    "ErrorBudget",
    "FlatGround",
    "GroundModel",
    "ground_model",
    "camera_poses",
    "ground_sigma_m",
    "pixel_to_terrain",
    "ray_to_ground",
    "LocalFrame",
    "body_to_enu",
    "euler_zyx_to_matrix",
    "footprint_polygon",
    "ground_to_pixel_homography",
    "gsd_at_centre",
    "gsd_at_pixels",
    "matrix_to_euler_zyx",
    "mount_to_body",
    "pixel_to_ground",
    "pixel_to_ray_enu",
    "utm_crs_for",
    "world_to_camera",
    "world_to_pixel",
]
