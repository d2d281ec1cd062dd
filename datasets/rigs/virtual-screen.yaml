# The real display path without camera hardware: the projector is the X screen,
# the camera grabs the same screen, so the transport is the identity.
#   Xvfb :99 -screen 0 32x24x24 &  DISPLAY=:99 reflectance6d devices check datasets/rigs/virtual-screen.yaml
# (tests/devices/test_devices_xvfb_e2e.py runs brute force through it on a 32×24 Xvfb screen)
name: virtual-screen
projector:
  backend: display
  display: 0            # the only screen; x11_display unset = $DISPLAY
  channels: 1
  vsync: true
  confirm_swaps: 1
cameras:
  - backend: screen-grab
    channels: 1         # region unset = the whole screen
exposures_s: [1.0]      # a screen grab has no exposure: one "exposure" only
black_frames: 2
output_scale: 0.00392156862745098   # 1/255: a full-intensity pixel reads 1.0
sync:
  latency_s: 0.0        # the grab reads the frame buffer: no pipeline delay
  stale_check: true
  stale_timeout_s: 0.2
  min_change_dn: 0.5
