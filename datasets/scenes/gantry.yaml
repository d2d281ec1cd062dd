# Fig. 11 of the seed: one camera moved by a gantry to many positions (80 in the seed;
# 3×3 stations by default). The gantry base frame sits in front of the scene; its axes
# are the world axes; the camera looks along world +y at every station.
name: gantry
description: a camera moved by an XZ gantry through a grid of stations
channels: 1
effects: [direct, shadows]
projector:
  shape: [32, 32]
  fov_deg: 34
  position: [-0.1, -1.0, 0.35]
  look_at: [0.0, 0.1, 0.08]
gantry:
  camera:
    shape: [32, 40]
    fov_deg: 30
  world_from_base: {translation: [-0.15, -1.0, 0.1]}
  tcp_from_cam: {rotation_deg: [-90, 0, 0]}
  axes: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
  stations: {x: [0.0, 0.3, 3], y: [0.0, 0.0, 1], z: [0.0, 0.2, 3]}
  workspace: {min: [-0.01, -0.01, -0.01], max: [0.31, 0.01, 0.21]}
objects:
  - name: floor
    shape: rectangle
    center: [0, 0.1, 0]
    normal: [0, 0, 1]
    size: [0.8, 0.6]
    material: {albedo: 0.7, checker: {size: 0.05, albedo: 0.45}}
  - name: wall
    shape: rectangle
    center: [0, 0.4, 0.25]
    normal: [0, -1, 0]
    size: [0.8, 0.5]
    material: {albedo: 0.75}
  - name: ball
    shape: sphere
    center: [-0.07, 0.1, 0.06]
    radius: 0.06
    material: {albedo: 0.85}
  - name: post
    shape: cylinder
    center: [0.1, 0.15, 0.08]
    axis: [0, 0, 1]
    radius: 0.025
    height: 0.16
    material: {albedo: 0.6}
