# Fig. 14 of the seed: a box whose walls light each other (diffuse inter-reflection).
# An open box (floor, back and side walls, coloured like a Cornell box) with a white
# cube inside; projector and camera look in from the front. World: z up, metres.
name: box
description: open box with coloured walls and a cube; diffuse inter-reflection dominates the dual image
channels: 3
effects: [direct, shadows, interreflection]
light_power: 1.0
projector:
  shape: [32, 32]
  fov_deg: 34
  position: [-0.12, -1.0, 0.42]
  look_at: [0.0, 0.3, 0.2]
camera:
  shape: [32, 40]
  fov_deg: 40
  position: [0.15, -1.0, 0.36]
  look_at: [0.0, 0.3, 0.2]
objects:
  - name: floor
    shape: rectangle
    center: [0, 0.3, 0]
    normal: [0, 0, 1]
    size: [0.6, 0.6]
    material: {albedo: [0.75, 0.75, 0.75]}
  - name: back-wall
    shape: rectangle
    center: [0, 0.6, 0.25]
    normal: [0, -1, 0]
    size: [0.6, 0.5]
    material: {albedo: [0.75, 0.75, 0.75]}
  - name: left-wall
    shape: rectangle
    center: [-0.3, 0.3, 0.25]
    normal: [1, 0, 0]
    u_axis: [0, 1, 0]
    size: [0.6, 0.5]
    material: {albedo: [0.8, 0.15, 0.1]}
  - name: right-wall
    shape: rectangle
    center: [0.3, 0.3, 0.25]
    normal: [-1, 0, 0]
    u_axis: [0, 1, 0]
    size: [0.6, 0.5]
    material: {albedo: [0.12, 0.7, 0.15]}
  - name: cube
    shape: box
    center: [0.05, 0.35, 0.08]
    size: [0.16, 0.16, 0.16]
    rotation_deg: [0, 0, 25]
    material: {albedo: [0.8, 0.8, 0.75]}
interreflection:
  patch_size: 0.06
