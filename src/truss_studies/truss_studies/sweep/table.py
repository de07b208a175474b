"""The Monte Carlo table: one row per scenario and mode.

Its columns (COLUMNS), held in the batch files of DIR/batches/ as float arrays and read one
column at a time (:func:`column`).
"""

from typing import Iterator, Sequence

import numpy as np

from fuzzy_fl_controller.core.controller import law_names
from fuzzy_fl_controller.core.metrics import DIVERGENCE_KEYS, METRIC_KEYS, THEOREM_KEYS

DRAWN = ('alpha2', 'alpha3', 'gamma', 'xi')        # the plant parameters drawn per scenario
COLUMNS = ('scenario', 'mode') + DRAWN + METRIC_KEYS + DIVERGENCE_KEYS + THEOREM_KEYS
INTEGER_COLUMNS = ('scenario', 'snap_through_count', 'diverged', 'theorem_holds')
HISTOGRAM_KEYS = ('max_abs_error', 'rms_error', 'rms_force', 'max_abs_force')


def column(paths: Sequence[str], name: str) -> np.ndarray:
    """Return column ``name`` of every run in the batch files ``paths``, in their order.

    Read batch by batch: the client holds one batch and the column (8 MB per 10^6 runs). A
    memory map would not do: a column of the row-major batches touches every page, and all
    files would count as resident.
    """
    i = COLUMNS.index(name)
    return np.concatenate([np.load(p)[:, i].copy() for p in paths])


def csv_rows(table: np.ndarray) -> Iterator[list]:
    """Yield the rows of a batch as montecarlo.csv holds them.

    The mode by name, the integer columns as integers, the others as ``repr`` of the float
    (every bit kept; ``diverged_tau`` is ``nan`` for a run that did not diverge).
    """
    for row in table:
        yield [law_names()[int(v)] if k == 'mode' else int(v) if k in INTEGER_COLUMNS
               else repr(float(v)) for k, v in zip(COLUMNS, row)]
