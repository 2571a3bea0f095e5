# Heated chessboard for the Lepton thermal cameras: 7x4 inner corners (one odd, one even count, so
# its orientation is unique), 30 mm squares, black paint on aluminium, warmed above ambient.
spec: chessboard:7x4:0.03
detector: auto
