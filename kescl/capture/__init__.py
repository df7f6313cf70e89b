"""OGM capture: the wire protocol, the OGM client and the plan runner, the virtual OGM and fabric, plans, capture files.

The names other parts of kescl use:

* :func:`read_capture`, :func:`write_capture`, :class:`Capture`, :func:`describe_capture`
* :func:`capture_sim` — capture a plan from a fresh virtual OGM in one call
* :mod:`kescl.capture.fabric` (``VirtualFabric``, ``FABRICS``) and
  :mod:`kescl.capture.plans` (``specular_plan``, ``full_plan``)
"""

from kescl.capture.runner import capture_sim, run_capture
from kescl.capture.file import (Capture, describe_capture, export_csv, import_csv, read_capture,
                                write_capture)

__all__ = ["Capture", "capture_sim", "describe_capture", "export_csv", "import_csv", "read_capture",
           "run_capture", "write_capture"]
