# flamectl on the real robot: Spot + Unitree Z1 + relay-switched torch + 2 Lepton 3.5 + RealSense D435.
# Spot credentials are NOT read from here: set BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD, or
# point base.credentials_file at a file readable only by you (chmod 600).
# Relative paths resolve against this file's folder.
name: spot-z1
cameras:
  cam0:
    backend: lepton             # PureThermal UVC board, V4L2
    mount: body
    device: /dev/video0
    calibration: ../calib/spot-z1/cam0.yaml
  cam1:
    backend: lepton
    mount: ee
    device: /dev/video2
    calibration: ../calib/spot-z1/cam1.yaml
  rgbd:
    backend: realsense
    calibration: ../calib/spot-z1/rgbd.yaml
base:
  backend: spot
  hostname: 192.168.80.3
  walk_timeout_s: 30
  max_speed_mps: 0.5
arm:
  backend: z1
  calibration: ../calib/spot-z1/arm.yaml
torch:
  backend: relay                # plain relay board: the software watchdog is the only guard
  port: /dev/ttyUSB0
  protocol: lcus
  baud: 9600
  gas_channel: 1
  igniter_channel: 2
# safety: the defaults (flamectl/config/schema.py SafetyConfig) are the safe settings. A setting that
# weakens them (person_check: false, purge_s: 0, keep_out: [], a 0° horizon/cone, a watchdog or E-stop
# keep-alive over 1 s, ...) is refused unless listed in unsafe_ok, and is then printed by
# `flamectl hw check` and logged at every trial start:
#   safety:
#     person_check: false
#     unsafe_ok: [person_check]
