# A capture run on a real rig: `reflectance6d capture datasets/runs/real-rig-example.yaml`
#
# The rig is the machine-vision rig of datasets/rigs/lab-genicam.yaml (projector on the
# second monitor output, a 12-bit Basler camera through GenTL); check it first with
# `reflectance6d devices check datasets/rigs/lab-genicam.yaml` and the manual steps of
# docs/real-devices.md. The devices are opened once for the run and closed at its end
# (also on errors and Ctrl-C). Every frame is journaled before the planner sees it: an
# interrupted run continues with `--resume` (replayed frames are the measured ones, the
# rest is measured anew). The run digest covers the rig config's content: edit the rig
# config and the run refuses to resume into this field (choose another output.field).
#
# Without a positioner the run is one position whose views are the rig's cameras (a
# fixed camera or a camera array). For cameras carried by a robot or a gantry, add e.g.
#   positioner:
#     kind: ur
#     host: 192.168.1.10
#     workspace: {min: [-0.6, -0.2, 0.0], max: [0.6, 1.2, 0.8], max_speed_m_s: 0.25,
#                 max_acceleration_m_s2: 1.2, reference_rotvec: [0.0, 3.1416, 0.0], max_rotation_deg: 60}
#     speed_m_s: 0.1
#   positions:
#     stations: [[0.1, 0.5, 0.4, 0.0, 3.1416, 0.0], [0.3, 0.5, 0.4, 0.0, 3.1416, 0.0]]
# (one position per station; the black frame is measured again at each).
name: lab-genicam-fixed
rig:
  kind: devices
  config: ../rigs/lab-genicam.yaml     # relative to this file
method:
  name: adaptive-hierarchical
  settings: {threshold: null}          # 3 × the noise measured from the black frames
hdr:
  exposures_s: [0.002, 0.008, 0.032]   # replaces the rig config's bracket (its camera sets exposure)
output:
  field: out/runs/lab-genicam.r6d
  value_dtype: float16
journal: {fsync: true, max_bytes: 8589934592, min_free_bytes: 2147483648}
relight:
  - {kind: area-light, positions: all, output: out/runs/lab-genicam-area.png}
