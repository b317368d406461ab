"""Parameter studies: a scene's motion for every sample of a design, one Dask task a sample.

:func:`sweep` (``fibrewrap sweep``) runs them; :mod:`.design` reads and samples a design,
:mod:`.fields` names the scene fields it varies, :mod:`.task` solves one sample,
:mod:`.engine` is the Dask side, :mod:`.folder` and :mod:`.tables` the results, and
:mod:`.report` draws ``sweep.html``.  The format and the results are in docs/sweeps.md.
"""

from .design import Design, Parameter, load_design
from .runner import SweepResult, sweep

__all__ = ["Design", "Parameter", "SweepResult", "load_design", "sweep"]
