# The custom checkerboard mounted on the torch nozzle head (paper, "Hardware System").
# 5x4 inner corners (6x5 squares of 12 mm: 72x60 mm); one odd and one even count so the
# detected corner order (and so the board pose) is unique. Heated with the nozzle for thermal views.
spec: chessboard:5x4:0.012
# Pose of the nozzle frame {H} (origin: centre of the nozzle tip, +Z along the nozzle) in the board
# frame (origin: first inner corner, x along a row, y down a column, z into the board), metres.
# From the mount's CAD: the tip sits 50 mm behind the board plane, behind the board centre.
T_board_nozzle:
  - [1.0, 0.0, 0.0, 0.024]
  - [0.0, 1.0, 0.0, 0.018]
  - [0.0, 0.0, 1.0, 0.050]
  - [0.0, 0.0, 0.0, 1.0]
