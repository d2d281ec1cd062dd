# Demo capture runs (simulated): `reflectance6d capture datasets/runs/demo.yaml`
#
# 1. the `gantry` scene (Fig. 11 of the seed): one camera moved by a simulated gantry
#    to 9 stations (3 × 3 in the x-z plane), captured position by position;
# 2. the `mirror-array` scene (Fig. 15): one camera looking at a 4 × 4 mirror array,
#    16 virtual views captured at once, each pattern observed by all views.
#
# Both use adaptive multiplexed illumination with hierarchical assembly (the noise
# threshold is 3 × the sensor noise measured from black frames; both scenes have
# ideal sensors, so it is 0 here). Every frame is journaled before the
# planner sees it: interrupt the command (Ctrl-C, kill -9) and run it again, it
# resumes. Afterwards each field is relit by area lights in the dual domain (the
# image is seen from the projector, lit from the camera positions):
#   gantry-area-all      all 9 stations lit: a large, soft area light
#   gantry-area-left     the 3 stations at x = 0: the light moves, the shadows turn
#   mirror-array-area    all 16 mirror views
#   mirror-array-quarter the 2 × 2 mirrors of one corner (views 0, 1, 4, 5)
# Outputs go to out/runs/ (relative to the working directory).
defaults:
  method: {name: adaptive-hierarchical}
  journal: {fsync: true, max_bytes: 1073741824}
runs:
  - name: gantry
    rig: {kind: scene, scene: gantry}
    positioner: {kind: simulated}
    positions: {stations: scene}
    output: {field: out/runs/gantry.r6d}
    relight:
      - {kind: area-light, positions: all, output: out/runs/gantry-area-all.png}
      - {kind: area-light, positions: [0, 1, 2], output: out/runs/gantry-area-left.png}
  - name: mirror-array
    rig: {kind: scene, scene: mirror-array}
    output: {field: out/runs/mirror-array.r6d}
    relight:
      - {kind: area-light, positions: all, output: out/runs/mirror-array-area.png}
      - {kind: area-light, positions: all, views: [0, 1, 4, 5], output: out/runs/mirror-array-quarter.png}
