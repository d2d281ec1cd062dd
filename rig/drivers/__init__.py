"""Positioner drivers for real hardware: a Universal Robots arm (ur-rtde) and a G-code gantry.

Both implement :class:`rig.interfaces.Positioner` and check every target against a
:class:`rig.workspace.Workspace` before anything is sent.
"""
