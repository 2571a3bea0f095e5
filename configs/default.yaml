# flamectl default config: every device simulated (the built-in field simulator).
# Relative paths resolve against this file's folder.
name: sim-default
cameras:
  cam0:                         # body-mounted Lepton 3.5: side view of the flame
    backend: sim
    mount: body
    calibration: ../calib/sim/cam0.yaml
  cam1:                         # end-effector Lepton 3.5 near the nozzle
    backend: sim
    mount: ee
    calibration: ../calib/sim/cam1.yaml
  rgbd:                         # RealSense D435 on the end effector
    backend: sim
    calibration: ../calib/sim/rgbd.yaml
base:
  backend: sim
arm:
  backend: sim
  calibration: ../calib/sim/arm.yaml
torch:
  backend: sim
sim:
  seed: 0
  wind: light
