"""The Kinect (v1, 2010 to 2015) depth error model: ideal depth in, Kinect depth out.

The Kinect measures depth by triangulation: its IR camera sees a projected speckle pattern shifted by
the disparity ``d = f b / Z`` [px] against a reference, with the baseline ``b`` = 7.5 cm between
projector and camera and the focal length ``f`` [px]. The disparity is reported in steps of 1/8 pixel
("raw units"), so the depth resolution falls with the square of the distance, and so does its random
error (Khoshelham and Oude Elberink 2012, Sensors 12(2):1437-1454, eq. 9; the same quadratic law in
Smisek, Jancosek and Pajdla 2011, "3D with Kinect", ICCV Workshop on Consumer Depth Cameras, the
thesis's [11]):

    sigma_Z = (m / (f b)) Z^2 sigma_d

with ``m`` the raw disparity unit [px] (1/8) and ``sigma_d`` the disparity noise in raw units. Here
each pixel's disparity gets Gaussian noise of ``sigma_d`` raw units and is rounded to a whole raw unit;
the depth is ``f b / (m d)`` of the result. The quantisation step at ``Z`` is ``(m / (f b)) Z^2``.

Pixels without a measurement are 0 (what the Kinect drivers report): out of the usable range, at depth
edges (the pattern is broken there, and the projector's shadow lies beside every edge), and on
surfaces that return too little infrared (dark ones; a shiny surface is marked the same way: by a dark
colour in its model, our convention).

SI units: metres, pixels, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import nonnegative_finite, positive_finite, whole_number

__all__ = [
    "KINECT_BASELINE_M",
    "KINECT_FOV_X_RAD",
    "KINECT_FRAME_RATE_HZ",
    "KINECT_HEIGHT",
    "KINECT_WIDTH",
    "KinectModel",
    "depth_sigma_m",
    "edge_mask",
    "focal_length_px",
    "kinect_depth",
    "look_at_rpy",
    "luminance",
    "quantisation_step_m",
]

#: The Kinect v1's depth and colour images [px] and rate [Hz].
KINECT_WIDTH, KINECT_HEIGHT = 640, 480
KINECT_FRAME_RATE_HZ = 30.0
#: Its horizontal field of view [rad] (about 57 x 43 degrees; square pixels give 57 x 44.2 here).
KINECT_FOV_X_RAD = math.radians(57.0)
#: Projector-to-IR-camera baseline [m].
KINECT_BASELINE_M = 0.075


def focal_length_px(width: int = KINECT_WIDTH, fov_x_rad: float = KINECT_FOV_X_RAD) -> float:
    """The focal length [px] of a pinhole camera ``width`` pixels wide seeing ``fov_x_rad``: 589.4 px
    for the Kinect."""
    return (width / 2.0) / math.tan(fov_x_rad / 2.0)


@dataclass(frozen=True)
class KinectModel:
    """The error model's parameters (validated on construction, ConfigurationError naming the field).

    Attributes:
        focal_px: focal length f [px], in (0, 1e4].
        baseline_m: projector-camera baseline b [m], in (0, 1].
        disparity_unit_px: the raw disparity step m [px] (1/8 on the Kinect), in (0, 1]; 0 turns off the
            quantisation (a continuous disparity, for testing the noise alone).
        sigma_disparity: disparity noise sigma_d [raw units], in [0, 10]. 0.565 (ours) gives
            sigma_Z = 4.0 cm at 5 m, Khoshelham and Oude Elberink's "about 4 cm at the maximum range" (5 m:
            our reading).
        min_depth_m, max_depth_m: the usable range [m] (0.8 to 4 m); outside it a pixel is 0.
        edge_jump_m: a depth step [m] between neighbouring pixels larger than this is an edge, in (0, 10].
        edge_width_px: pixels within this many of an edge are 0, in [0, 20] (0 keeps edges).
        dark_luminance: a pixel whose colour's relative luminance (0 black .. 1 white) is below this
            returns no depth, in [0, 1] (0: no surface is too dark).
    """

    focal_px: float = focal_length_px()
    baseline_m: float = KINECT_BASELINE_M
    disparity_unit_px: float = 0.125
    sigma_disparity: float = 0.565
    min_depth_m: float = 0.8
    max_depth_m: float = 4.0
    edge_jump_m: float = 0.05
    edge_width_px: int = 1
    dark_luminance: float = 0.05

    def __post_init__(self):
        positive_finite(self.focal_px, "KinectModel.focal_px", maximum=1e4)
        positive_finite(self.baseline_m, "KinectModel.baseline_m", maximum=1.0)
        nonnegative_finite(self.disparity_unit_px, "KinectModel.disparity_unit_px", maximum=1.0)
        nonnegative_finite(self.sigma_disparity, "KinectModel.sigma_disparity", maximum=10.0)
        positive_finite(self.min_depth_m, "KinectModel.min_depth_m", maximum=100.0)
        positive_finite(self.max_depth_m, "KinectModel.max_depth_m", maximum=100.0)
        if self.max_depth_m <= self.min_depth_m:
            raise ConfigurationError(
                f"KinectModel.max_depth_m ({self.max_depth_m}) must exceed min_depth_m ({self.min_depth_m})"
            )
        positive_finite(self.edge_jump_m, "KinectModel.edge_jump_m", maximum=10.0)
        whole_number(self.edge_width_px, "KinectModel.edge_width_px", minimum=0, maximum=20)
        nonnegative_finite(self.dark_luminance, "KinectModel.dark_luminance", maximum=1.0)

    @property
    def unit_per_fb(self) -> float:
        """m / (f b) [1/m per raw unit]: how much 1/Z changes per raw disparity unit (2.83e-3 here)."""
        unit = self.disparity_unit_px if self.disparity_unit_px > 0 else 1.0
        return unit / (self.focal_px * self.baseline_m)


def depth_sigma_m(z_m, model: KinectModel) -> np.ndarray:
    """The random error sigma_Z = (m / (f b)) Z^2 sigma_d [m] at depth ``z_m`` [m] (Khoshelham and Oude
    Elberink 2012, eq. 9); without quantisation the unit is 1 px."""
    return model.unit_per_fb * np.square(np.asarray(z_m, dtype=float)) * model.sigma_disparity


def quantisation_step_m(z_m, model: KinectModel) -> np.ndarray:
    """The depth step of one raw disparity unit at ``z_m`` [m], to first order (m / (f b)) Z^2."""
    return model.unit_per_fb * np.square(np.asarray(z_m, dtype=float))


def luminance(rgba: np.ndarray) -> np.ndarray:
    """Relative luminance in [0, 1] of an (H, W, 3 or 4) uint8 image: ITU-R BT.709's weights applied to the
    8-bit values as they are (no gamma decoding: ours, a threshold needs no more)."""
    rgb = np.asarray(rgba)[..., :3].astype(np.float32) / 255.0
    return rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def edge_mask(depth_m: np.ndarray, jump_m: float, width_px: int) -> np.ndarray:
    """True at every pixel within ``width_px`` (Chebyshev distance) of a depth step larger than
    ``jump_m`` between 4-neighbours, or of a pixel without depth (0, inf or NaN)."""
    z = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.inf)
    edge = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):  # inf - inf: both without depth, no edge between them
        dy = np.abs(np.diff(z, axis=0)) > jump_m
        dx = np.abs(np.diff(z, axis=1)) > jump_m
    edge[:-1, :] |= dy
    edge[1:, :] |= dy
    edge[:, :-1] |= dx
    edge[:, 1:] |= dx
    for _ in range(width_px - 1):  # grow the 1-pixel band to width_px
        grown = edge.copy()
        grown[:-1, :] |= edge[1:, :]
        grown[1:, :] |= edge[:-1, :]
        grown[:, :-1] |= edge[:, 1:]
        grown[:, 1:] |= edge[:, :-1]
        grown[:-1, :-1] |= edge[1:, 1:]
        grown[1:, 1:] |= edge[:-1, :-1]
        grown[:-1, 1:] |= edge[1:, :-1]
        grown[1:, :-1] |= edge[:-1, 1:]
        edge = grown
    return edge


def kinect_depth(
    depth_m: np.ndarray, model: KinectModel, rng: np.random.Generator, rgba: np.ndarray | None = None
) -> np.ndarray:
    """The depth image [m] (float32) a Kinect reports for the ideal depth ``depth_m`` [m] (H x W; 0, inf or
    NaN where nothing is seen): disparity noise and quantisation, then 0 out of range, at edges and where
    ``rgba`` (H x W x 4 uint8, the colour image, optional) is darker than ``model.dark_luminance``.

    Raises ConfigurationError for an input that is not a 2-D image or an ``rgba`` of another size."""
    depth = np.asarray(depth_m)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2 or depth.size == 0:
        raise ConfigurationError(f"kinect_depth: depth_m must be an H x W image, got shape {depth.shape}")
    depth = depth.astype(np.float64)
    seen = np.isfinite(depth) & (depth > 0)
    z = np.where(seen, depth, 1.0)
    disparity = 1.0 / (model.unit_per_fb * z)  # raw units (px if unquantised)
    if model.sigma_disparity > 0:
        disparity = disparity + rng.normal(0.0, model.sigma_disparity, size=disparity.shape)
    if model.disparity_unit_px > 0:
        disparity = np.round(disparity)
    with np.errstate(divide="ignore"):
        measured = np.where(disparity > 0, 1.0 / (model.unit_per_fb * np.maximum(disparity, 1e-12)), 0.0)
    valid = seen & (depth >= model.min_depth_m) & (depth <= model.max_depth_m)
    if model.edge_width_px > 0:
        valid &= ~edge_mask(depth, model.edge_jump_m, model.edge_width_px)
    if rgba is not None and model.dark_luminance > 0:
        colour = np.asarray(rgba)
        if colour.shape[:2] != depth.shape or colour.ndim != 3 or colour.shape[2] not in (3, 4):
            raise ConfigurationError(
                f"kinect_depth: rgba must be {depth.shape[0]} x {depth.shape[1]} x 4, got shape {colour.shape}"
            )
        valid &= luminance(colour) >= model.dark_luminance
    return np.where(valid, measured, 0.0).astype(np.float32)


def look_at_rpy(p_WC, target_W) -> list[float]:
    """Roll-pitch-yaw [rad] of a camera frame C at ``p_WC`` whose optical axis (+z) points at ``target_W``
    with the image's x to the right and y down (Drake's camera convention), W's +z up."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    z = np.asarray(target_W, dtype=float) - np.asarray(p_WC, dtype=float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ConfigurationError("look_at_rpy: the camera looks straight up or down; no image x axis")
    x /= np.linalg.norm(x)
    return RollPitchYaw(RotationMatrix(np.column_stack([x, np.cross(z, x), z]))).vector().tolist()
