"""The built-in field simulator: the default backend of every device (pure numpy/scipy/OpenCV).

Modules: :mod:`~.world` (``SimWorld``: state, dynamics, fault injection, boards, ground truth),
:mod:`~.devices` (the Protocol adapters and the registry factories), :mod:`~.flame` (flame physics,
truth and 3-D scoring), :mod:`~.field` (ground, plants, flaming heat), :mod:`~.render` (thermal and
RGB-D rendering), :mod:`~.wind`, :mod:`~.clock`, :mod:`~.mounts` (the robot's design = the
calibration files ``calib/sim/*.yaml``).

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
