# A machine-vision rig like the seed's adaptive experiments (a Basler camera):
# projector on the second monitor output, 12-bit mono camera through Basler's GenTL
# producer (any vendor's .cti works), software-triggered, HDR bracket of 3 exposures.
# Needs the extras: uv sync --extra display --extra genicam
name: lab-genicam
projector:
  backend: display
  display: 1                 # SDL display index of the projector (reflectance6d devices displays)
  shape: [1080, 1920]        # native resolution (H, W); a mismatch is an error
  channels: 1
  response: null             # after `reflectance6d devices gamma`: the .npz it wrote
cameras:
  - backend: genicam
    cti: /opt/pylon/lib/gentlproducer/gtl/ProducerU3V.cti
    serial: "40012345"
    pixel_format: Mono12
    gain_db: 0.0
    exposure_s: 0.01
    trigger: software
    timeout_s: 2.0
exposures_s: [0.004, 0.016, 0.064]
black_frames: 4
output_scale: 1.0
sync:
  latency_s: auto            # measured by flashing at open
  stale_timeout_s: 0.5
  measure: {flashes: 6, settle_s: 1.0}
