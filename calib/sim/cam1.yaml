model: pinhole
width: 160
height: 120
K:
- [148.0, 0.0, 79.1]
- [0.0, 148.3, 59.3]
- [0.0, 0.0, 1.0]
dist: [-0.105, 0.028, 0.0, 0.0, 0.0]
rms_px: 0.0
extrinsics:
  T_ee_cam:
  - [0.37953780496840467, 0.3938565559215312, 0.8371547455264141, 0.21713012928382294]
  - [0.9094515093502581, 0.007293341095668393, -0.4157460274208276, 0.048112493503161394]
  - [-0.16984995360700722, 0.9191429815503636, -0.3554253405799951, -0.03728667110609184]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T01:38:51+00:00', method: simulator design values (flamectl.hardware.sim.mounts),
  note: the simulator's nominal mounting; regenerate with `python -m flamectl.hardware.sim.mounts
    calib/sim`; replace by running `flamectl calibrate`}
