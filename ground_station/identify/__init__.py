"""System identification of a boat's hull from a recorded run (``flotilla identify``).

:mod:`.runs` reads the run (Motive CSV + thrust log, or MCAP), :mod:`.kinematics`
differentiates the poses, :mod:`.propulsion` replays the ESC and motor lag,
:mod:`.fit` solves the surge balance and :mod:`.refine` fits the simulated hull to the poses, :mod:`.report` turns groups into
:class:`hil_tests.hull_params.HullParams` fields and prints them.
"""

from .fit import fit_run
from .report import hull_params, physical, render, summary, yaml_snippet
from .runs import RunError, read_run

__all__ = ["RunError", "fit_run", "hull_params", "identify", "physical", "read_run", "render",
           "summary", "yaml_snippet"]


def identify(run, rng, thrust_fwd_n=None, mass_kg=None, arm_m=None, window_s=0.4, replicas=200,
             start_armed=True, time_offset_s=0.0, base=None):
    """Fit one boat's :class:`runs.Run`; returns :func:`report.summary`'s dict.

    ``thrust_fwd_n`` None: the scale is the nominal hull's (reported as assumed).
    """
    from hil_tests.hull_params import NOMINAL

    base = base or NOMINAL
    fit = fit_run(run, rng, window_s=window_s, replicas=replicas, start_armed=start_armed,
                  time_offset_s=time_offset_s, arm_m=arm_m)
    given = thrust_fwd_n is not None
    return summary(fit, run, thrust_fwd_n if given else base.thrust_fwd_n, given, mass_kg, arm_m, base)
