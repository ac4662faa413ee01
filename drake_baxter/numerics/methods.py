"""The registry of planner methods: every redundancy-resolution method is declared here once.

A method is a weighting rule (the weights W of the weighted least-norm SR solve,
eq. 3.27 with 3.18) and a post-filter (what happens to the rates after the
solve). The NumPy reference (:func:`drake_baxter.numerics.redundancy.resolve_rates`)
and the compiled kernel (:mod:`drake_baxter.numerics.planner_kernel`) branch on
those two rules, the kernel by their integer codes (their positions in
:data:`WEIGHTINGS` and :data:`POST_FILTERS`). The scenario schema (``planner.method``),
the teleoperation planner, ``move`` and its CLI help take their lists of
methods from here.

``drake_qp`` is the one method that is not ours: Drake's differential-IK QP
(``DoDifferentialInverseKinematics`` in ``move``, its
``DifferentialInverseKinematicsIntegrator`` in the teleoperation diagram). It
has no weighting rule, no post-filter and no compiled form.
"""

from __future__ import annotations

from dataclasses import dataclass

from drake_baxter.errors import ConfigurationError

__all__ = [
    "WEIGHTINGS",
    "POST_FILTERS",
    "PlannerMethod",
    "REGISTRY",
    "THESIS_METHODS",
    "COMPILED_METHODS",
    "TELEOP_METHODS",
    "MOVE_METHODS",
    "RECOMMENDED_MOVE_METHOD",
    "planner_method",
    "describe",
]

#: Weighting rules, in the order of their kernel codes (0, 1, ...).
WEIGHTINGS = {
    "none": "no weights: the SR inverse itself (3.18)",
    "chan_dubey": "Chan-Dubey weights W = 1 + |dH/dq| at q (3.28, 3.29)",
    "chan_dubey_forecast": "Chan-Dubey weights at the forecast q_fore (3.6.2.1)",
    "original": "Alqasemi's four conditions, q against q_prev (3.6.2)",
    "original_forecast": "Alqasemi's four conditions, q_fore against q (4.4.2)",
    "new": "the five new conditions, q against q_fore (3.6.2.2)",
}

#: Post-filters on the solved rates, in the order of their kernel codes (0, 1, ...).
POST_FILTERS = {
    "none": "none",
    "safety_clamp": "safety conditions on the rates: a joint past a limit stops (3.40), each rate is clamped "
    "to its speed limit (3.41)",
    "safety_resolve": "safety conditions by re-solving: all rates scaled alike to the speed limits, and a joint "
    "whose step would then end past a limit frozen and the weighted solve repeated",
}


@dataclass(frozen=True)
class PlannerMethod:
    """One planner method.

    Attributes:
        name: what scenario files, ``--method`` and the code call it.
        origin: "thesis", "ours" or "drake".
        section: where it is defined (the thesis's test or equation, ours, Drake's API).
        summary: one line for help texts.
        weighting: key of WEIGHTINGS; None for Drake's QP.
        post_filter: key of POST_FILTERS; None for Drake's QP.
        teleop: available as the teleoperation planner (``planner.method``).
        move: available to ``drake-baxter move``.
    """

    name: str
    origin: str
    section: str
    summary: str
    weighting: str | None
    post_filter: str | None
    teleop: bool
    move: bool

    def __post_init__(self):
        if self.origin not in ("thesis", "ours", "drake"):
            raise ConfigurationError(f"method {self.name}: origin must be thesis, ours or drake, got {self.origin!r}")
        if (self.weighting is None) != (self.post_filter is None):
            raise ConfigurationError(f"method {self.name}: weighting and post_filter are both set or both None")
        if self.weighting is not None and (self.weighting not in WEIGHTINGS or self.post_filter not in POST_FILTERS):
            raise ConfigurationError(
                f"method {self.name}: weighting must be one of {tuple(WEIGHTINGS)} and "
                f"post_filter one of {tuple(POST_FILTERS)}, got {self.weighting!r}, "
                f"{self.post_filter!r}"
            )
        if not (self.teleop or self.move):
            raise ConfigurationError(f"method {self.name}: must be a teleop method, a move method or both")

    @property
    def compiled(self) -> bool:
        """Whether the NumPy reference and the compiled kernel implement it (all but Drake's QP)."""
        return self.weighting is not None

    @property
    def drake_integrator(self) -> bool:
        """Whether the teleoperation runs it in Drake's DifferentialInverseKinematicsIntegrator (the
        operator station's planner for Drake's QP) rather than in ForecastWLNDiffIK."""
        return not self.compiled

    @property
    def batches(self) -> bool:
        """Whether its teleoperation planner may solve a batch of ticks at once (ForecastWLNDiffIK, where
        nothing can tell); Drake's integrator steps every tick."""
        return not self.drake_integrator

    @property
    def kernel_codes(self) -> tuple[int, int]:
        """(weighting code, post-filter code) of the compiled kernel."""
        if not self.compiled:
            raise ConfigurationError(f"method {self.name} has no compiled form (it is Drake's QP)")
        return tuple(WEIGHTINGS).index(self.weighting), tuple(POST_FILTERS).index(self.post_filter)


#: Every method, in the order of the thesis's tests (4.4.1, 4.4.2), then ours, then Drake's.
REGISTRY = (
    PlannerMethod(
        "pinv",
        "thesis",
        "4.4.1 test 1",
        "SR inverse without weights (the damping stays on)",
        "none",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "wln",
        "thesis",
        "4.4.1 test 2",
        "weighted least norm, Chan-Dubey weights at q",
        "chan_dubey",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "wln_original",
        "thesis",
        "4.4.1 test 3",
        "weighted least norm with Alqasemi's four conditions",
        "original",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast",
        "thesis",
        "4.4.1 test 4",
        "forecast, then the unweighted SR inverse (identical to pinv, as the thesis observes)",
        "none",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast_wln",
        "thesis",
        "4.4.1 test 5",
        "Chan-Dubey weights at the forecast",
        "chan_dubey_forecast",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast_original",
        "thesis",
        "4.4.2, eq. 4.8",
        "the four original conditions on the forecast",
        "original_forecast",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast_new",
        "thesis",
        "4.4.2, eq. 4.9",
        "the five new conditions on the forecast",
        "new",
        "none",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast_new_safety",
        "thesis",
        "4.4.2, eq. 4.10",
        "the new conditions, then the safety conditions 3.40, 3.41 (the thesis's best)",
        "new",
        "safety_clamp",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "forecast_new_safety_resolve",
        "ours",
        "docs/thesis_ch4.md, finding 4",
        "the new conditions, then the safety conditions applied by re-solving with the offending "
        "joint frozen: no step leaves the limits",
        "new",
        "safety_resolve",
        teleop=True,
        move=True,
    ),
    PlannerMethod(
        "drake_qp",
        "drake",
        "DoDifferentialInverseKinematics",
        "Drake's differential-IK QP with the position and speed limits (no compiled form)",
        None,
        None,
        teleop=True,
        move=True,
    ),
)

_BY_NAME = {method.name: method for method in REGISTRY}

#: The thesis's eight variants.
THESIS_METHODS = tuple(m.name for m in REGISTRY if m.origin == "thesis")
#: The methods of the NumPy reference and the compiled kernel (the ForecastWLNDiffIK planner).
COMPILED_METHODS = tuple(m.name for m in REGISTRY if m.compiled)
#: The choices of a scenario's ``planner.method``.
TELEOP_METHODS = tuple(m.name for m in REGISTRY if m.teleop)
#: The choices of ``drake-baxter move --method``.
MOVE_METHODS = tuple(m.name for m in REGISTRY if m.move)
#: ``move``'s default (docs/thesis_ch4.md: never past a limit, reaches wherever the goal is reachable).
RECOMMENDED_MOVE_METHOD = "forecast_new_safety_resolve"


def planner_method(name: str, choices: tuple[str, ...] = COMPILED_METHODS) -> PlannerMethod:
    """The registry entry of method ``name``; ConfigurationError listing ``choices`` if it is not one of them."""
    if name not in choices:
        raise ConfigurationError(f"method must be one of {choices}, got {name!r}")
    return _BY_NAME[name]


def describe(names: tuple[str, ...] = MOVE_METHODS, sep: str = "\n") -> str:
    """``name (section): summary`` per method, joined by ``sep``, for help texts."""
    return sep.join(f"{m.name} ({m.section}): {m.summary}" for m in (_BY_NAME[n] for n in names))
