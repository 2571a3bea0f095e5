extrinsics:
  T_body_arm:
  - [1.0, 0.0, 0.0, 0.15]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.09]
  - [0.0, 0.0, 0.0, 1.0]
  T_ee_nozzle:
  - [0.0, 0.0, -1.0, 0.12]
  - [0.0, 1.0, 0.0, 0.0]
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T00:43:01+00:00', method: nominal CAD values, note: replace
    by running `flamectl calibrate`}
