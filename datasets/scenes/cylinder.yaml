# Fig. 13 of the seed (Appendix A): a diffuse cylinder with projector and camera placed
# symmetrically about the plane x = 0, with identical optics. By reciprocity the dual
# image equals the primal image mirrored horizontally.
name: cylinder
description: symmetric set-up for the reciprocity check (dual = mirrored primal)
channels: 1
effects: [direct, shadows]
projector:
  shape: [32, 32]
  fov_deg: 20
  position: [-0.35, -1.0, 0.0]
  look_at: [0.0, 0.0, 0.0]
camera:
  shape: [32, 32]
  fov_deg: 20
  position: [0.35, -1.0, 0.0]
  look_at: [0.0, 0.0, 0.0]
objects:
  - name: cylinder
    shape: cylinder
    center: [0, 0, 0]
    axis: [0, 0, 1]
    radius: 0.1
    height: 0.4
    material: {albedo: 0.8}
