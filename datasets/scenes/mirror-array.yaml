# Fig. 15 of the seed: one camera looks at a 4×4 array of planar mirrors; each mirror
# tile of the image is a virtual camera seeing the scene from its own viewpoint.
name: mirror-array
description: 16 virtual views of a small scene through a 4x4 planar-mirror array
channels: 1
effects: [direct, shadows]
projector:
  shape: [32, 32]
  fov_deg: 30
  position: [0.0, -0.55, 1.0]
  look_at: [0.0, 0.0, 0.05]
mirror_array:
  camera:
    shape: [64, 64]
    fov_deg: 40
    position: [0.0, -0.35, 0.25]
    look_at: [0.0, 0.1, 0.9]
  rows: 4
  cols: 4
  plane_distance: 0.7
  target: [0.0, 0.0, 0.05]
  reflectance: 0.9
objects:
  - name: floor
    shape: rectangle
    center: [0, 0, 0]
    normal: [0, 0, 1]
    size: [0.6, 0.6]
    material: {albedo: 0.7, checker: {size: 0.05, albedo: 0.4}}
  - name: ball
    shape: sphere
    center: [-0.06, 0.02, 0.05]
    radius: 0.05
    material: {albedo: 0.85}
  - name: block
    shape: box
    center: [0.08, -0.03, 0.04]
    size: [0.07, 0.07, 0.08]
    rotation_deg: [0, 0, 20]
    material: {albedo: 0.6}
