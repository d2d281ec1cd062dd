# One camera carried by a Universal Robots arm (ur-rtde reports TCP poses as
# [x, y, z, rx, ry, rz], metres and axis-angle radians, in the base frame). Stations
# lie on an arc around the scene; tcp_from_cam is the hand-eye transform.
name: robot
description: a robot-mounted camera at 12 stations on an arc around the scene
channels: 1
effects: [direct, shadows]
projector:
  shape: [32, 32]
  fov_deg: 34
  position: [-0.1, -1.0, 0.35]
  look_at: [0.0, 0.1, 0.08]
robot:
  camera:
    shape: [32, 40]
    fov_deg: 34
  world_from_base: {translation: [0.0, -0.75, 0.0]}
  tcp_from_cam: {translation: [0.0, 0.03, 0.06]}
  workspace: {min: [-0.6, -0.2, 0.0], max: [0.6, 1.2, 0.8]}
  stations:
    - [-0.430693, 0.134907, 0.385227, -1.851547, 0.583791, -0.408775]
    - [-0.370706, 0.220577, 0.569171, -2.100781, 0.662374, -0.34481]
    - [-0.269095, 0.048983, 0.385227, -1.89531, 0.351275, -0.245965]
    - [-0.231615, 0.146621, 0.569171, -2.152569, 0.398955, -0.207683]
    - [-0.091511, 0.004707, 0.385227, -1.917136, 0.117257, -0.082104]
    - [-0.078765, 0.108512, 0.569171, -2.17843, 0.133239, -0.06936]
    - [0.091511, 0.004707, 0.385227, -1.917136, -0.117257, 0.082104]
    - [0.078765, 0.108512, 0.569171, -2.17843, -0.133239, 0.06936]
    - [0.269095, 0.048983, 0.385227, -1.89531, -0.351275, 0.245965]
    - [0.231615, 0.146621, 0.569171, -2.152569, -0.398955, 0.207683]
    - [0.430693, 0.134907, 0.385227, -1.851547, -0.583791, 0.408775]
    - [0.370706, 0.220577, 0.569171, -2.100781, -0.662374, 0.34481]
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
