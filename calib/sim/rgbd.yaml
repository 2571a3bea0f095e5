model: pinhole
width: 640
height: 480
K:
- [615.0, 0.0, 319.5]
- [0.0, 615.0, 239.5]
- [0.0, 0.0, 1.0]
dist: [0.0, 0.0, 0.0, 0.0, 0.0]
rms_px: 0.0
extrinsics:
  T_ee_cam:
  - [0.0, 0.28556879414103326, 0.9583582126808515, 0.03156545791572398]
  - [0.999939561044316, -0.010536461397589838, 0.0031396241363721507, 0.0004237300346879949]
  - [0.010994282991654862, 0.9583002905113059, -0.2855515346613394, -0.03853861367847421]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T01:38:51+00:00', method: simulator design values (flamectl.hardware.sim.mounts),
  note: the simulator's nominal mounting; regenerate with `python -m flamectl.hardware.sim.mounts
    calib/sim`; replace by running `flamectl calibrate`}
