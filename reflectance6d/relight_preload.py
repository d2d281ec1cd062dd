"""Imported by worker processes before their first relight task (see executors.preload).

Imports the relight task code and runs every kernel once on tiny arrays, so compiled
kernels (from numba's on-disk cache) are in memory before work arrives. In a
``forkserver`` pool this happens once in the server and every forked worker inherits it.
"""

from . import relight_gather, relight_kernels, relight_packed

relight_kernels.warm_up()
relight_gather.warm_up()
relight_packed.warm_up()
