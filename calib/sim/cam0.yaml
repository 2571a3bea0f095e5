model: pinhole
width: 160
height: 120
K:
- [146.9, 0.0, 80.4]
- [0.0, 147.2, 60.7]
- [0.0, 0.0, 1.0]
dist: [-0.075, 0.018, 0.0, 0.0, 0.0]
rms_px: 0.0
extrinsics:
  T_body_cam:
  - [0.9572541987605636, -0.12671271455383482, 0.26001593590714744, 0.47]
  - [-0.28924798867973384, -0.4193504632362748, 0.8605119348552059, -0.14]
  - [0.0, -0.8989377492095435, -0.4380763895099573, 0.02]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T01:38:51+00:00', method: simulator design values (flamectl.hardware.sim.mounts),
  note: the simulator's nominal mounting; regenerate with `python -m flamectl.hardware.sim.mounts
    calib/sim`; replace by running `flamectl calibrate`}
