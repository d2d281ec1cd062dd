"""Calibration of every rig kind (see docs/calibration.md).

Modules, one job each:

- ``boards``: ChArUco / chessboard specs, printable images, the board frame
- ``detect``: OpenCV corner detection into mrcal observation grids (mirrored views too)
- ``imageset``: reading image files and detecting the board in each, with named errors
- ``intrinsics``: the mrcal solve (seeded like mrcal-calibrate-cameras)
- ``array``: camera arrays (and single cameras) in a board world frame
- ``colmap_poses``: camera-array poses by pycolmap SfM with fixed intrinsics, aligned to mrcal
- ``graycode``: Gray-code patterns (OpenCV) and a vectorised decoder
- ``projector``: projector as an inverse camera (Moreno & Taubin) solved with mrcal
- ``mirrors``: planar mirror planes and virtual cameras
- ``handeye``: robot-mounted cameras (ur-rtde poses), degenerate-motion checks
- ``gantry``: the axis model C(p) = C0 + A p
- ``refine``: reprojection refinement with outlier rejection (hand-eye, gantry)
- ``models``: transforms (4x4 ↔ mrcal rt), model files, horizontal flips
- ``report``: report.json / report.md and PNG plots (residuals, uncertainty)
- ``record``: the per-position calibration record the field store keeps
- ``workflows``: file-in, files-out functions behind ``reflectance6d calibrate``
"""
