"""Physical constants of Mars used by the simulator (SI units).

Values are the paper's Table 9 where it gives them (g, R), otherwise cited inline.
"""

from __future__ import annotations

#: Surface gravity [m s^-2] (paper Table 9; assumed constant).
MARS_GRAVITY_MS2 = 3.72
#: Mean planetary radius [m] (paper Table 9).
MARS_RADIUS_M = 3.3895e6
#: Length of a mean solar day, one sol [s] (Allison & McEwen 2000: 1.0274912517 d).
SOL_S = 88775.24414688
#: Specific gas constant of CO2 [J kg^-1 K^-1] (8.314462618 / 0.0440095).
R_CO2_JKGK = 188.92
#: Mean surface pressure at the areoid (the 610 Pa "datum") [Pa].
P_DATUM_PA = 610.0
#: Pressure scale height near the surface [m] (R_CO2 * ~210 K / 3.72; MCD uses ~10-11 km).
SCALE_HEIGHT_M = 10.8e3
