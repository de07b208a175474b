"""What a sweep is told.

Where it runs and what it writes (:class:`SweepSetup`, the options every ``scripts/sweep``
command shares) and what it computes (:class:`GammaSweep` for bifurcation and lyapunov,
:class:`MonteCarloStudy` for montecarlo, :class:`CompareLawsStudy` for compare_laws). The
defaults are the command line's.
"""

from dataclasses import dataclass, fields
from typing import Mapping, Optional, Sequence, Tuple


@dataclass(frozen=True)
class SweepSetup:
    """Where a sweep runs and what it writes.

    Attributes
    ----------
    out : str
        Output directory DIR.
    params : str or None
        Parameter YAML file (None: the paper case).
    overrides : sequence of str
        ``NODE.PARAM=VALUE`` assignments, as ``--set``.
    workers : int or None
        LocalCluster processes on 127.0.0.1 (None: one per CPU).
    scheduler : str or None
        The address of a Dask scheduler to run on instead of a LocalCluster.
    connect_timeout : float
        Seconds the scheduler gets to answer.
    batch_size : int or None
        Items per task (None: the sweep's default).
    resume : bool
        Compute only the batches missing in DIR/batches.
    quiet : bool
        No progress bar, no cluster line.
    """

    out: str
    params: Optional[str] = None
    overrides: Sequence[str] = ()
    workers: Optional[int] = None
    scheduler: Optional[str] = None
    connect_timeout: float = 10.0
    batch_size: Optional[int] = None
    resume: bool = False
    quiet: bool = False


@dataclass(frozen=True)
class GammaSweep:
    """The grid and horizon of a sweep of the uncontrolled truss over the forcing amplitude.

    ``points`` values of gamma in [gamma_min, gamma_max] (times ``xi_points`` values of the
    damping xi in [xi_min, xi_max]: a Lyapunov map); ``transient`` forcing periods 2 pi/Omega
    discarded, then ``periods`` recorded.
    """

    gamma_min: float
    gamma_max: float
    points: int
    transient: int
    periods: int
    xi_points: int = 0
    xi_min: float = 0.01
    xi_max: float = 0.1


@dataclass(frozen=True)
class MonteCarloStudy:
    """Random plants under each control mode.

    ``scenarios`` plants with alpha2, alpha3 drawn uniformly within +-``spread`` (a fraction)
    of the parameter file's values, gamma and xi within +-``gamma_spread`` and
    +-``xi_spread`` (0: fixed); each run for ``periods`` forcing periods under each of
    ``modes``; the random streams from ``seed``; ``check`` random runs recomputed with the
    scalar core.
    """

    scenarios: int = 1000
    periods: float = 40.0
    spread: float = 0.2
    gamma_spread: float = 0.0
    xi_spread: float = 0.0
    modes: Sequence[str] = ('fl', 'fuzzy', 'adaptive')
    seed: int = 0
    check: int = 0


@dataclass(frozen=True)
class CompareLawsStudy:
    """The control laws compared on one set of random scenarios (``scripts/compare-laws``).

    ``scenarios`` plants drawn once (:func:`truss_studies.sweep.comparison.draw_unit`):
    alpha2, alpha3 uniformly within +-``level`` (a fraction) of the controller's estimates,
    for each of ``levels``; gamma uniform in ``gamma_range``; x(0) uniform in ``x0_range``
    with x'(0) = 0; each run for ``periods`` forcing periods under each of ``laws`` (empty:
    every law of the main-gain table that is registered), with its own defaults and with its
    main gain matched to FL's rms force on the paper case (to a relative ``match_rtol``).
    The Pareto sweep: ``pareto_points`` main-gain values per law (0: none) on the first
    ``pareto_scenarios`` scenarios at +-``pareto_level``. The random streams from ``seed``.
    """

    laws: Sequence[str] = ()
    scenarios: int = 10000
    levels: Sequence[float] = (0.2, 0.4)
    gamma_range: Tuple[float, float] = (0.01, 0.05)
    x0_range: Tuple[float, float] = (-1.0, 1.0)
    periods: float = 40.0
    seed: int = 0
    match_rtol: float = 1e-3
    pareto_scenarios: int = 1000
    pareto_points: int = 10
    pareto_level: float = 0.2


def from_options(cls, values: Mapping[str, object]):
    """Build the dataclass ``cls`` from the entries of ``values`` named as its fields.

    Fields missing in ``values`` keep their defaults; other entries are ignored.
    """
    return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})
