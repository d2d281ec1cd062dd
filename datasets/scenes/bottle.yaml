# Fig. 1 of the seed: a glass bottle refracts the background and focuses light into
# caustics on the table. A glass sphere (the body) and a glass cylinder (the neck) on a
# checkered table before a checkered wall. Refraction is traced from the camera
# (seeing the background through the glass), caustics from the projector (light
# focused through the glass onto the table: many projector pixels → one camera pixel).
name: bottle
description: glass bottle on a checkered table; refraction and caustics
channels: 1
effects: [direct, shadows, refraction, caustics]
light_power: 1.0
projector:
  shape: [32, 32]
  fov_deg: 30
  position: [-0.25, -0.9, 0.45]
  look_at: [0.0, 0.05, 0.08]
camera:
  shape: [32, 40]
  fov_deg: 34
  position: [0.2, -0.9, 0.3]
  look_at: [0.0, 0.05, 0.08]
objects:
  - name: table
    shape: rectangle
    center: [0, 0.1, 0]
    normal: [0, 0, 1]
    size: [0.8, 0.7]
    material: {albedo: 0.7, checker: {size: 0.04, albedo: 0.35}}
  - name: wall
    shape: rectangle
    center: [0, 0.4, 0.3]
    normal: [0, -1, 0]
    size: [0.8, 0.6]
    material: {albedo: 0.8, checker: {size: 0.05, albedo: 0.3}}
  - name: body
    shape: sphere
    center: [0, 0.05, 0.08]
    radius: 0.08
    material: {type: glass, ior: 1.5, transmittance: 0.92}
  - name: neck
    shape: cylinder
    center: [0, 0.05, 0.2]
    axis: [0, 0, 1]
    radius: 0.022
    height: 0.09
    material: {type: glass, ior: 1.5, transmittance: 0.92}
caustics:
  samples: 3
