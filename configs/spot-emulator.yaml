# The real Spot backend (bosdyn-client over gRPC/TLS) against the local emulator, the simulator for
# everything else. Start the emulator first, then use this config:
#   flamectl emulate spot &
#   FLAMECTL_CONFIG=configs/spot-emulator.yaml flamectl hw check          # read-only
#   FLAMECTL_CONFIG=configs/spot-emulator.yaml flamectl hw check --full   # lease, stand + sit
# The emulator writes its test CA and an owner-only login file to ~/.cache/flamectl/spot-emulator/
# (`flamectl emulate spot --dir DIR` elsewhere: then change the two paths below).
# Relative paths resolve against this file's folder.
name: spot-emulator
cameras:
  cam0:
    backend: sim
    mount: body
    calibration: ../calib/sim/cam0.yaml
  cam1:
    backend: sim
    mount: ee
    calibration: ../calib/sim/cam1.yaml
  rgbd:
    backend: sim
    calibration: ../calib/sim/rgbd.yaml
base:
  backend: spot
  hostname: 127.0.0.1
  port: 50443                                   # flamectl emulate spot --port
  certificate: ~/.cache/flamectl/spot-emulator/ca.pem
  credentials_file: ~/.cache/flamectl/spot-emulator/credentials
  estop: operator                               # the emulator runs an operator ("tablet") E-stop
  walk_timeout_s: 30
  max_speed_mps: 0.5
arm:
  backend: sim
  calibration: ../calib/sim/arm.yaml
torch:
  backend: sim
sim:
  seed: 0
  wind: light
