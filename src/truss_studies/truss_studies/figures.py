"""Figures written to files, on pyplot's non-interactive Agg backend.

The one pyplot set-up of :mod:`truss_studies.analyze` and :mod:`truss_studies.sweep`.
"""


def pyplot():
    """Return ``matplotlib.pyplot`` with the Agg backend selected (files only, no display).

    matplotlib is imported on first use, so a module that draws figures costs nothing to
    import where none is drawn.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: str, dpi: int) -> None:
    """Write ``fig`` to ``path`` at ``dpi`` dots per inch, then close it (freeing it)."""
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
