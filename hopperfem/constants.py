"""Physical constants shared by the continuum solvers, the DEM defaults and the studies.

STANDARD_GRAVITY : float [m/s^2]  the gravity magnitude every default uses (acting along -z).
The value is 9.81 (two decimals, the value the verification cases and stored results use),
not the exact CGPM 9.80665.
"""

STANDARD_GRAVITY = 9.81
