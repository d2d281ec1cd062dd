# A UVC webcam through OpenCV (no extra needed for the camera; 'display' for the projector).
# Webcams apply a tone curve: calibrate it once (reflectance6d devices response) and
# give the .npz as 'response', otherwise HDR merges are not linear.
name: webcam
projector:
  backend: display
  display: 1
  channels: 3
cameras:
  - backend: opencv
    source: 0                # /dev/video0
    api: v4l2
    width: 1280
    height: 720
    channels: 3
    exposure_s: 0.02
    gain: 0
    white_balance_k: 5000
    buffer_size: 1
    flush_frames: 2          # drop frames queued before the pattern changed
    response: null           # e.g. calib/webcam_response.npz
exposures_s: [0.005, 0.02, 0.08]
black_frames: 4
sync:
  latency_s: auto
  stale_timeout_s: 0.6
