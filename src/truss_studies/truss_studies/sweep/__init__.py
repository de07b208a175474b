"""Parameter sweeps on the compiled batch engine, on a Dask cluster.

The engine is :mod:`fuzzy_fl_controller.core.batch`; ``scripts/sweep`` and
``scripts/compare-laws`` are the commands and :func:`run_sweep` their one call.

* :func:`bifurcation` and :func:`lyapunov` (:mod:`.gamma`): the uncontrolled truss over the
  forcing amplitude gamma (and the damping xi);
* :func:`montecarlo` (:mod:`.monte_carlo`): random plants under each control mode, with
  Theorem 1 and its Corollary over the plants (:mod:`.theorem`);
* :func:`compare_laws` (:mod:`.comparison`): the control laws on one set of random
  scenarios, at their defaults and with their main gains matched to one force budget
  (:mod:`.law_gains`), with its table (:mod:`.comparison_table`) and figures
  (:mod:`.comparison_figures`);
* where each runs and what it computes (:mod:`.options`); the cluster, the batches and
  DIR/run.json (:mod:`.cluster`); the Monte Carlo table (:mod:`.table`); the figures
  (:mod:`.figures`).

Each sweep writes its CSV, figures and DIR/run.json and returns the summary the command
prints. No rclpy.
"""

from typing import Mapping

from truss_studies.sweep.cluster import SchedulerUnreachable, batches
from truss_studies.sweep.comparison import compare_laws
from truss_studies.sweep.gamma import GAMMA_BATCH, bifurcation, lyapunov
from truss_studies.sweep.monte_carlo import (
    RANDOM_BLOCK,
    check_against_scalar,
    draw_scenarios,
    format_summary,
    montecarlo,
)
from truss_studies.sweep.options import (
    CompareLawsStudy,
    GammaSweep,
    MonteCarloStudy,
    SweepSetup,
    from_options,
)
from truss_studies.sweep.theorem import theorem_summary

__all__ = ['GAMMA_BATCH', 'RANDOM_BLOCK', 'SWEEPS', 'CompareLawsStudy', 'GammaSweep',
           'MonteCarloStudy', 'SchedulerUnreachable', 'SweepSetup', 'batches', 'bifurcation',
           'check_against_scalar', 'compare_laws', 'draw_scenarios', 'format_summary',
           'lyapunov', 'montecarlo', 'run_sweep', 'theorem_summary']

# command -> (the sweep, the dataclass of what it computes)
SWEEPS = {'bifurcation': (bifurcation, GammaSweep), 'lyapunov': (lyapunov, GammaSweep),
          'montecarlo': (montecarlo, MonteCarloStudy),
          'compare_laws': (compare_laws, CompareLawsStudy)}


def run_sweep(command: str, options: Mapping[str, object]) -> str:
    """Run the sweep ``command`` (a key of SWEEPS) with ``options``, and return its summary.

    ``scripts/sweep`` runs bifurcation, lyapunov and montecarlo, ``scripts/compare-laws``
    compare_laws.

    ``options`` holds the fields of :class:`SweepSetup` and of the sweep's dataclass by name
    (the parsed command line); a missing field keeps its default. Raises
    SchedulerUnreachable, or ValueError (ParameterError, ParameterFileError) for options or
    parameters that are not accepted.
    """
    sweep, spec = SWEEPS[command]
    return sweep(from_options(SweepSetup, options), from_options(spec, options))
