"""matplotlib for the commands' --plot options: headless backend, one way to save.

Every plot is written without a display (Agg), and a path that cannot be
written is the user's one-line error, not a traceback.
"""

from .errors import UsageError


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, option, dpi=100):
    """Write ``fig`` to ``path`` and close it; ``option`` names the flag in errors."""
    plt = pyplot()
    try:
        fig.savefig(path, dpi=dpi)
    except OSError as err:
        raise UsageError(f"{option} {path}: cannot write: {err.strerror or err}") from None
    finally:
        plt.close(fig)
