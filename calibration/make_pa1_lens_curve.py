"""Write pa1_lens_curve.csv: a representative radial distortion curve for the PA-1 lens.

The real curve (Angenieux 5.9 mm f/1.8 R7 documentation) is not public. This one is
made to have the character the PA-1 analysis reports: moderate barrel distortion that
reaches about 38 px (0.27 mm on the film) at the edges of the 1920x1080 scan. Its
shape is not a Brown polynomial (a tangent/equidistant blend, as wide lenses behave),
so fitting k1, k2, k3 to it leaves an honest, small residual.

    python calibration/make_pa1_lens_curve.py   # rewrites calibration/pa1_lens_curve.csv
"""

from pathlib import Path

import numpy as np

FOCAL_LENGTH_MM = 5.9
EQUIDISTANT_SHARE = 0.09  # 0 = distortion-free pinhole, 1 = equidistant fisheye

field_angle = np.radians(np.arange(0.0, 60.5, 2.0))
ideal_mm = FOCAL_LENGTH_MM * np.tan(field_angle)
real_mm = FOCAL_LENGTH_MM * ((1 - EQUIDISTANT_SHARE) * np.tan(field_angle) + EQUIDISTANT_SHARE * field_angle)

lines = [
    "# Representative radial distortion curve for the PA-1 on-board camera lens",
    "# (Angenieux 5.9 mm f/1.8 R7 on a LOCAM III 16 mm camera). NOT the maker's curve,",
    "# which is not public: made by calibration/make_pa1_lens_curve.py to match the",
    "# reported ~38 px (0.27 mm) barrel distortion at the frame edges.",
    "# radius_mm: ideal (paraxial) image height on the film, mm",
    "# displacement_mm: real minus ideal image height, mm (negative = barrel)",
    "radius_mm,displacement_mm",
]
lines += [f"{r:.4f},{d:.4f}" for r, d in zip(ideal_mm, real_mm - ideal_mm)]
Path(__file__).with_name("pa1_lens_curve.csv").write_text("\n".join(lines) + "\n")
