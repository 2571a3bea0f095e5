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
  - [0.0730406655217446, 0.33018073754298843, 0.9410875313889292, 0.1965064186032523]
  - [0.996983670420908, 0.0006552706460200199, -0.07760883670327112, 0.020184266570504452]
  - [-0.026241609977194012, 0.9439175023146614, -0.32913694221380885, -0.03892273289041754]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T01:11:48+00:00', method: simulator design values (flamectl.hardware.sim.mounts),
  note: the simulator's nominal mounting; regenerate with `python -m flamectl.hardware.sim.mounts
    calib/sim`; replace by running `flamectl calibrate`}
