# Printed chessboard, 9x6 inner corners (10x7 squares), 25 mm squares: RGB-D / grey cameras.
spec: chessboard:9x6:0.025
