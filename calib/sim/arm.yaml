extrinsics:
  T_body_arm:
  - [1.0, 0.0, 0.0, 0.15]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.1]
  - [0.0, 0.0, 0.0, 1.0]
  T_ee_nozzle:
  - [-0.42261826174069944, 0.0, 0.9063077870366499, 0.26]
  - [0.0, 1.0, 0.0, 0.0]
  - [-0.9063077870366499, 0.0, -0.42261826174069944, -0.04]
  - [0.0, 0.0, 0.0, 1.0]
provenance: {date: '2026-12-14T01:38:51+00:00', method: simulator design values (flamectl.hardware.sim.mounts),
  note: the simulator's nominal mounting; regenerate with `python -m flamectl.hardware.sim.mounts
    calib/sim`; replace by running `flamectl calibrate`}
