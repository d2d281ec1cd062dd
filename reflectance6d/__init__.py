"""reflectance6d: data model, field store, relighting and the top-level CLI.

`reflectance6d.transport` and `reflectance6d.errors` are leaf modules (numpy/scipy
only) that every other package imports; nothing here imports hardware drivers.
"""

__version__ = "0.1.0"
