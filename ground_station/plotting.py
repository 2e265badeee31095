"""matplotlib for the commands' --plot options: headless backend, one way to save.

Every plot is written without a display (Agg), and a path that cannot be
written is the user's one-line error, not a traceback. Commands call
:func:`check_plot_path` / :func:`check_plot_dir` on their options *before*
any long computation, so a typo costs nothing.
"""

import os
from pathlib import Path

from .errors import UsageError


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _formats():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return sorted(FigureCanvasAgg.get_supported_filetypes())


def check_plot_path(path, option):
    """Raise :class:`UsageError` unless ``path`` names a writable file of an image format matplotlib knows."""
    p = Path(path)
    suffix = p.suffix.lower().lstrip(".")
    if not suffix or suffix not in _formats():
        raise UsageError(f"{option} {path}: the file name must end in an image format "
                         f"({', '.join('.' + f for f in _formats())}), e.g. .png")
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a directory")
    parent = p.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: cannot write: no directory {str(parent)!r}")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UsageError(f"{option} {path}: cannot write: permission denied")


def check_plot_dir(path, option):
    """Create directory ``path`` (and parents) for plots, or raise :class:`UsageError`."""
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{option} {path}: cannot create the directory: {err.strerror or err}") from None
    if not os.access(path, os.W_OK):
        raise UsageError(f"{option} {path}: cannot write into the directory: permission denied")


def save_figure(fig, path, option, dpi=100):
    """Write ``fig`` to ``path`` and close it; ``option`` names the flag in errors."""
    plt = pyplot()
    try:
        fig.savefig(path, dpi=dpi)
    except OSError as err:
        raise UsageError(f"{option} {path}: cannot write: {err.strerror or err}") from None
    except ValueError as err:  # unknown image format
        raise UsageError(f"{option} {path}: {err}") from None
    finally:
        plt.close(fig)
