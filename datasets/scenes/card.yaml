# Fig. 16 of the seed: the camera cannot see the card's face; only light the card
# reflects onto the table (twice-diffused light) reaches it, yet the dual image from
# the projector reads the card. The projector's frustum falls entirely on the card.
name: card
description: a playing card seen only through the light it bounces onto the table
channels: 1
effects: [direct, shadows, interreflection]
light_power: 20.0
projector:
  shape: [24, 24]
  fov_deg: 5
  position: [0.0, -1.0, 0.1]
  look_at: [0.0, 0.0, 0.1]
camera:
  shape: [32, 40]
  fov_deg: 40
  position: [0.0, 0.45, 0.35]
  look_at: [0.0, -0.12, 0.0]
objects:
  - name: card
    shape: rectangle
    center: [0, 0, 0.1]
    normal: [0, -1, 0]
    size: [0.12, 0.16]
    material: {albedo: 0.85, checker: {size: 0.03, albedo: 0.1}}
  - name: table
    shape: rectangle
    center: [0, -0.11, 0]
    normal: [0, 0, 1]
    size: [0.3, 0.2]
    material: {albedo: 0.8}
interreflection:
  patch_size: 0.01
