# A DSLR like the seed's Canon EOS 20D through libgphoto2 (extras: display, gphoto2).
# Turn the mode dial to M first (the 20D's exposure program cannot be set over USB).
name: dslr
projector:
  backend: display
  display: 1
  channels: 3
cameras:
  - backend: gphoto2
    port: null               # autodetect; or e.g. "usb:001,004"
    serial: null
    iso: 100
    white_balance: Daylight
    image_format: raw        # linear via rawpy; "jpeg" needs a response curve
    exposure_s: 0.0166
    config: {capturetarget: "Internal RAM"}
exposures_s: [0.004, 0.0166, 0.0666, 0.25]
black_frames: 2
sync:
  latency_s: 0.2             # a DSLR's shot takes far longer than any projector lag
  stale_check: false         # each shot starts after show() returns
