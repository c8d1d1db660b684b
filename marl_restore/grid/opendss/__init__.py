"""OpenDSS feeders: import a circuit as a feeder folder, and solve it unbalanced as a reference.

* :func:`import_dss` / :func:`write_feeder_folder` (``marl-restore import-dss``): compile a master
  file with OpenDSSDirect.py and produce the documented CSV feeder folder
  (``docs/feeder_format.md``); the decisions it takes are listed in :mod:`.tables`.
* ``load_feeder("path/Master.dss")`` imports through a cache (:mod:`.cache`) and reads the folder.
* :func:`marl_restore.grid.opendss.reference.run_opendss`: the unbalanced three-phase power flow of
  a feeder in a given switch and damage state (also exported as ``marl_restore.grid.run_opendss``);
  :mod:`.compare` holds the figures that measure the balanced models against it.
"""

from .cache import cache_root, cached_folder
from .importer import DssSource, import_dss, read_source, write_feeder_folder
from .tables import FeederTables

__all__ = ["DssSource", "FeederTables", "cache_root", "cached_folder", "import_dss", "read_source",
           "write_feeder_folder"]
