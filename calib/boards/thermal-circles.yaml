# Heated asymmetric circle grid for the Lepton thermal cameras: 4 circles per row, 11 rows,
# grid unit 20 mm (neighbours in a row 40 mm apart). High-emissivity (black) circles on a
# low-emissivity aluminium plate, warmed ~25 K above ambient: circles read hot.
spec: circles:4x11:0.02
