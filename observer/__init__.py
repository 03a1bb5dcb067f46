"""observer: the estimation side of the toolkit (sections 3-5 of Kfoury et al. 2006).

Consumes :mod:`crank_slider`'s public API and state only; ``crank_slider``
never imports this package. Nominal reduced model (eq. 13), measured states
(eq. 15-16), sliding-mode observer (eq. 17-28), the P-omega method (eq. 30),
the paper's two cases and their accuracy table, and the command line.
"""

from .cases import CASES, CaseResult, accuracy_table, run_case, simulate_case_plant
from .metrics import compare
from .nominal import NominalModel
from .p_omega import TabulatedPOmega, gas_torque, p_omega_friction
from .pipeline import (
    DEFAULT_METHOD,
    METHODS,
    EstimateResult,
    EstimationError,
    EstimationWarning,
    estimate,
)
from .sampled import (
    KalmanObserver,
    SampledDataEstimator,
    SampledSlidingModeObserver,
    design_kalman,
    design_sampled_smo,
)
from .smo import Estimator, ObserverGains, SlidingModeObserver, design_gains

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "EstimateResult",
    "EstimationError",
    "EstimationWarning",
    "KalmanObserver",
    "SampledDataEstimator",
    "SampledSlidingModeObserver",
    "compare",
    "design_kalman",
    "design_sampled_smo",
    "estimate",
    "CASES",
    "CaseResult",
    "Estimator",
    "NominalModel",
    "ObserverGains",
    "SlidingModeObserver",
    "TabulatedPOmega",
    "accuracy_table",
    "design_gains",
    "gas_torque",
    "p_omega_friction",
    "run_case",
    "simulate_case_plant",
]
