"""The built-in field simulator: the default backend of every device (pure numpy/scipy/OpenCV).

Modules, by concern (each imports only those listed after it; ``pyproject.toml``'s "simulator"
import contract checks it):

- adapters: :mod:`~.devices` (the Protocol adapters and the registry factories);
- composition: :mod:`~.world` (``SimWorld``: builds every part from one seed, advances them in a
  fixed order; the torch's relay channels, valve, igniter and burner head);
- fault injection and truth: :mod:`~.injection` (what each fault does), :mod:`~.truth` (ground
  truth for scoring);
- device models: :mod:`~.rig` (true mounting, frames), :mod:`~.cameras` (sensors), :mod:`~.base`
  (Spot), :mod:`~.arm` (Z1 joints), :mod:`~.render` (thermal and RGB-D rendering);
- the world's state: :mod:`~.environment` (time, field, heat map, wind, flame, people, boards),
  :mod:`~.scene`, :mod:`~.field` (ground, plants, flaming heat), :mod:`~.flame` (flame physics
  and its truth — the simulator's own, not the fitter's);
- :mod:`~.faults` (active fault names), :mod:`~.radiometry`, :mod:`~.scoring` (a fit against the
  true flame in 3-D: ``compare_fit``), :mod:`~.wind`, :mod:`~.clock`, :mod:`~.mounts` (the robot's
  design = the calibration files ``calib/sim/*.yaml``).

Typical use::

    robot = open_robot(config, seed=3)          # every sim device shares robot.sim (a SimWorld)
    world = robot.sim
    world.truth.weeds()                         # true weeds: position, radius, polygon(), bbox()
    world.truth.flame()                         # true flame in {H}: center, radius, inside(points)
    compare_fit(world.truth.flame(), center, radius)   # 3-D IoU / centre-line / tip errors
    world.inject("thermal-dropout")             # faults: see world.FAULTS; world.clear()
    world.place_board(board, T_nozzle_board, parent="nozzle")
    robot.clock.sleep(1.0)                      # simulated time passes only here

Nothing here imports a hardware SDK.
"""
