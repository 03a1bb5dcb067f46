"""The plant's model description and its workspace, split as Pinocchio splits Model and Data.

:class:`PlantDescription` is immutable and picklable: the engine parameters,
the lumping and the closure and solver settings, i.e. everything that builds
the Pinocchio model. A process that receives one (a Dask or multiprocessing
worker) rebuilds the same plant with :meth:`PlantDescription.build`.

:class:`Workspace` holds what the algorithms write into: Pinocchio's
``Data``, the constraint datas and the proximal settings (whose iteration
count Pinocchio updates on each call). :meth:`CrankSlider.create_workspace`
makes a fresh one, e.g. for a second thread on the same model.

``CrankSlider`` keeps its attributes (``data``, ``constraint_datas``,
``prox`` read its current workspace) and pickles as its description.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from . import _pin as P
from .urdf import ElasticSpec

if TYPE_CHECKING:  # pragma: no cover
    from .params import EngineParameters
    from .plant import CrankSlider

__all__ = ["PlantDescription", "Workspace", "create_workspace"]


@dataclass(frozen=True)
class PlantDescription:
    """What builds a :class:`~crank_slider.plant.CrankSlider` (immutable, picklable).

    Parameters
    ----------
    params : EngineParameters
    elastic : bool
        Elastic (default) or rigid plant.
    spec : ElasticSpec
        Lumping of the elastic plant.
    baumgarte : (float, float)
        Closure Baumgarte gains Kp (1/s^2) and Kd (1/s).
    solver_accuracy, solver_mu, solver_max_iter : float, float, int
        Pinocchio proximal settings of the constrained dynamics.
    reduction : ModalReduction or None
        The Ritz reduction of the elastic plant (None: the full lumped plant).
    """

    params: EngineParameters
    elastic: bool = True
    spec: ElasticSpec = field(default_factory=ElasticSpec)
    baumgarte: tuple[float, float] = (1.0e4, 200.0)
    solver_accuracy: float = 1e-12
    solver_mu: float = 1e-9
    solver_max_iter: int = 30
    reduction: object = None

    def build(self) -> CrankSlider:
        """The plant this describes (builds the URDF and the Pinocchio model)."""
        from .plant import CrankSlider

        return CrankSlider(self.params, self.elastic, spec=self.spec, baumgarte=self.baumgarte,
                           solver_accuracy=self.solver_accuracy, solver_mu=self.solver_mu,
                           solver_max_iter=self.solver_max_iter, reduction=self.reduction)


@dataclass
class Workspace:
    """Mutable scratch space of one plant: Pinocchio Data, constraint datas, solver settings.

    Attributes
    ----------
    data : pinocchio.Data
    constraint_datas : StdVec of RigidConstraintData
    prox : pinocchio.ProximalSettings
        Its ``iter`` holds the iterations of the last constrained-dynamics call.
    """

    data: object
    constraint_datas: object
    prox: object


def create_workspace(model, constraint_models, accuracy: float, mu: float,
                     max_iter: int) -> Workspace:
    """A fresh :class:`Workspace` for ``model`` and its closures (dynamics initialised)."""
    data = model.createData()
    cdatas = P.constraint_datas(constraint_models)
    P.init_constraint_dynamics(model, data, constraint_models, cdatas)
    return Workspace(data, cdatas, P.proximal_settings(accuracy, mu, max_iter))
