"""How Baxter measures its joint angles: the hardware specification's accuracy as an error model.

The thesis (5.2.3, citing Rethink's specification): "The typical accuracy of its joints is +-0.10
degrees, and when the joints approach the joint limit, the accuracy is worst, which is +-0.25
degrees." The model (ours: the text gives bounds, not a distribution): each measured angle is the
true one plus an error drawn uniformly in [-a, a], independently per joint and per state sample,
with a = 0.10 deg, or 0.25 deg for a joint within NEAR_LIMIT_BAND_RAD of a limit (the band is ours;
"approach" is not quantified). A uniform error on [-a, a] has mean 0, variance a^2 / 3 and never
exceeds a: the accuracy read as a bound.

The draws are a pure function of (seed, stream, sample index): any run with the same seed gives
the same errors, whatever else the diagram does. Models, by name: JOINT_SENSING_MODELS.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "JOINT_SENSING_MODELS",
    "NEAR_LIMIT_BAND_RAD",
    "SPEC_ACCURACY_RAD",
    "SPEC_NEAR_LIMIT_ACCURACY_RAD",
    "accuracy_bounds",
    "measurement_errors",
]

#: Thesis 5.2.3: typical and near-limit joint accuracy [rad].
SPEC_ACCURACY_RAD = math.radians(0.10)
SPEC_NEAR_LIMIT_ACCURACY_RAD = math.radians(0.25)
#: A joint this close to a limit has the near-limit accuracy [rad] (ours: about 5.7 degrees).
NEAR_LIMIT_BAND_RAD = 0.1

#: The robot.joint_sensing choices: name -> what it is.
JOINT_SENSING_MODELS = {
    "exact": "the plant's joint angles as they are (default: every existing log unchanged)",
    "rethink_spec": "plus a uniform error within +-0.10 deg, +-0.25 deg near a limit (thesis 5.2.3; the "
    "distribution and the band ours)",
}


def accuracy_bounds(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Per joint the error bound a [rad]: SPEC_ACCURACY_RAD, or SPEC_NEAR_LIMIT_ACCURACY_RAD within
    NEAR_LIMIT_BAND_RAD of (or past) a limit."""
    q = np.asarray(q, dtype=float)
    near = np.minimum(q - lower, upper - q) <= NEAR_LIMIT_BAND_RAD
    return np.where(near, SPEC_NEAR_LIMIT_ACCURACY_RAD, SPEC_ACCURACY_RAD)


def measurement_errors(seed: int, stream: int, sample: int, bounds: np.ndarray) -> np.ndarray:
    """The errors [rad] of state sample ``sample`` on ``stream`` (one per arm): uniform in [-bounds, bounds]."""
    unit = np.random.default_rng((int(seed), int(stream), int(sample))).uniform(-1.0, 1.0, len(bounds))
    return unit * np.asarray(bounds, dtype=float)
