# A translucent (subsurface-scattering) wax ball and a diffuse floor lighting each
# other: the most expensive combination of effects, for the simulation benchmark.
name: wax
description: subsurface-scattering wax ball on a diffuse floor with inter-reflection
channels: 3
effects: [direct, shadows, interreflection, subsurface]
projector:
  shape: [32, 32]
  fov_deg: 30
  position: [-0.2, -0.9, 0.4]
  look_at: [0.0, 0.0, 0.07]
camera:
  shape: [32, 40]
  fov_deg: 30
  position: [0.2, -0.9, 0.35]
  look_at: [0.0, 0.0, 0.07]
objects:
  - name: floor
    shape: rectangle
    center: [0, 0.05, 0]
    normal: [0, 0, 1]
    size: [0.6, 0.5]
    material: {albedo: [0.7, 0.7, 0.7]}
  - name: wall
    shape: rectangle
    center: [0, 0.3, 0.2]
    normal: [0, -1, 0]
    size: [0.6, 0.4]
    material: {albedo: [0.6, 0.65, 0.7]}
  - name: wax-ball
    shape: sphere
    center: [0, 0, 0.07]
    radius: 0.07
    material: {type: subsurface, albedo: [0.9, 0.75, 0.55], mean_free_path: 0.006}
interreflection:
  patch_size: 0.05
