# The seed's Fig. 9 setting: direct light only, no conflicts but the ones a footprint
# straddling block edges makes. A flat diffuse wall, lit and seen from nearly the same
# place, projector in sharp focus (blur 0.2 px), camera pixels about half a projector
# pixel: every camera pixel sees at most 2x2 projector pixels above a 1e-3 threshold.
# Scale it with load_scene(projector=..., camera=...) keeping camera = 2 x projector.
name: wall
description: a flat wall in direct light, camera finer than the projector (the Fig. 9 frame-count setting)
channels: 1
effects: [direct]
blur_px: 0.2
projector:
  shape: [64, 64]
  fov_deg: 20
  position: [-0.05, -1.0, 0.0]
  look_at: [0.0, 0.0, 0.0]
camera:
  shape: [128, 128]
  fov_deg: 24
  position: [0.05, -1.0, 0.0]
  look_at: [0.0, 0.0, 0.0]
objects:
  - name: wall
    shape: rectangle
    center: [0, 0, 0]
    normal: [0, -1, 0]
    size: [1.0, 1.0]
    material: {albedo: 0.8}
