# A 2×2 camera array watching a small scene; every camera observes each pattern at
# once (one shared capture, four transports).
name: array
description: 2x2 camera array around a ball and a block
channels: 1
effects: [direct, shadows]
projector:
  shape: [32, 32]
  fov_deg: 32
  position: [0.0, -1.0, 0.45]
  look_at: [0.0, 0.05, 0.06]
camera_array:
  rows: 2
  cols: 2
  spacing: 0.3
  shape: [24, 32]
  fov_deg: 30
  position: [0.0, -0.9, 0.3]
  look_at: [0.0, 0.05, 0.06]
objects:
  - name: floor
    shape: rectangle
    center: [0, 0.05, 0]
    normal: [0, 0, 1]
    size: [0.6, 0.5]
    material: {albedo: 0.7, checker: {size: 0.05, albedo: 0.4}}
  - name: ball
    shape: sphere
    center: [-0.05, 0.05, 0.05]
    radius: 0.05
    material: {albedo: 0.85}
  - name: block
    shape: box
    center: [0.08, 0.08, 0.05]
    size: [0.06, 0.06, 0.1]
    material: {albedo: 0.6}
