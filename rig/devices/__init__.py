"""Real devices: projector output, camera backends, synchronisation, radiometry, rig configs.

Nothing here imports a device SDK at import time: pygame-ce, mss, harvesters, gphoto2
and rawpy are optional extras, imported inside the constructor of the backend that
needs them. Import the submodule you use::

    from rig.devices.config import load_rig_config, open_rig
    with open_rig("datasets/rigs/lab-basler.yaml") as rig:
        result = capture.plan.capture(rig, "brute-force")

Submodules
----------
base           ControlReport and DeviceCamera (controls report, frame timestamps)
display        DisplayProjector: full-screen, pixel-exact pattern output (pygame-ce / SDL2)
screen_grab    ScreenGrabCamera: a camera that reads the X screen (mss)
opencv_camera  OpenCVCamera: cv2.VideoCapture (UVC webcams, video files, image sequences)
genicam_camera GenICamCamera: machine-vision cameras through harvesters (GenTL)
gphoto2_camera GPhoto2Camera: DSLRs through libgphoto2
sync           latency measurement and stale/dropped-frame re-acquisition
radiometry     camera response curves, projector gamma, black level and ambient per run
config         rig configuration YAML → a RealRig implementing the rig protocol
fakes          in-memory devices (projector, cameras, a lagging camera) for tests
fake_sdks      stand-ins for the harvesters and gphoto2 APIs, for contract tests
cli            the ``reflectance6d devices`` subcommand (check, latency, response, gamma)
"""

__all__: list[str] = []
