"""crank_slider: an elastic, closed-loop single-cylinder crank-slider on Pinocchio.

The plant of Kfoury, Chalhoub, Henein and Bryzik, J. Sound Vib. 291 (2006),
section 2: its motion, friction torque and sensor signals are the "exact"
values the observer package is judged against.
"""

from .acquisition import AcquisitionSettings, acquire, simulate_bench
from .friction import FrictionComponents, FrictionParameters
from .params import EngineParameters, ParameterError
from .plant import AssemblyError, CrankSlider, DynamicsSolution
from .records import BenchRecord, RecordError, TruthRecord, write_bench_pair
from .simulate import SimulationError, SimulationResult, signal_unit, simulate
from .urdf import ElasticSpec, build_urdf

__all__ = [
    "AcquisitionSettings", "acquire", "simulate_bench",
    "AssemblyError",
    "BenchRecord", "RecordError", "TruthRecord", "write_bench_pair",
    "CrankSlider",
    "DynamicsSolution",
    "ElasticSpec",
    "EngineParameters",
    "FrictionComponents",
    "FrictionParameters",
    "ParameterError",
    "SimulationError",
    "SimulationResult",
    "build_urdf",
    "signal_unit",
    "simulate",
]
__version__ = "0.1.0"
