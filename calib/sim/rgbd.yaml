model: pinhole
width: 640
height: 480
K:
- [615.0, 0.0, 319.5]
- [0.0, 615.0, 239.5]
- [0.0, 0.0, 1.0]
dist: [0.0, 0.0, 0.0, 0.0, 0.0]
extrinsics:
  T_ee_cam:
  - [0.0, -0.43474906583117584, 0.9005516363645784, 0.02]
  - [-1.0, -0.0, 0.0, 0.0]
  - [0.0, -0.9005516363645784, -0.43474906583117584, 0.08]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T00:43:01+00:00', method: nominal CAD values, note: replace
    by running `flamectl calibrate`}
