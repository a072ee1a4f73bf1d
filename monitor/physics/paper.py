"""The numbers printed in the source paper, as data (no computation here).

Units: damping ``eta_m`` MPa*s, moduli MPa, frequency Hz, amplitude and offset mm, degC.
Laws are polynomial coefficients, highest power first, as printed (docs/physics.md §4).
"""
from __future__ import annotations

import pandas as pd

__all__ = [
    "TABLE1", "TABLE2", "TABLE3", "TABLE4", "PRINTED_LAWS", "PRINTED_R2", "SECTION4", "REFERENCE_POINT",
    "LAW_DOMAIN",
]

_COLUMNS = ["frequency_Hz", "amplitude_mm", "offset_mm", "eta_m_MPa_s", "E_m1_MPa", "E_m2_MPa"]

#: Table 1: changing load amplitude M at 0.1 Hz.
TABLE1 = pd.DataFrame(
    [
        (0.10, 0.75, 1.25, 7349.40, 1812.27, 16161.88),
        (0.10, 1.00, 1.50, 5829.19, 1811.64, 16333.88),
        (0.10, 1.10, 1.60, 4646.56, 1804.29, 16949.18),
        (0.10, 1.25, 1.75, 5726.50, 1789.69, 19332.34),
        (0.10, 1.50, 2.00, 6189.91, 1721.71, 29190.33),
    ],
    columns=_COLUMNS,
)

#: Table 2: identification and forecast (from eq. 5.1) at f 0.1 Hz, M 1.45 mm, x0 1.95 mm.
TABLE2 = pd.DataFrame(
    {
        "eta_m_MPa_s": [5816.84, 5598.40, 3.76],
        "E_m1_MPa": [1701.47, 1692.90, 0.50],
        "E_m2_MPa": [24285.60, 24586.00, 1.24],
    },
    index=["identification", "forecast", "relative_error_percent"],
)
TABLE2_POINT = {"frequency_Hz": 0.10, "amplitude_mm": 1.45, "offset_mm": 1.95}

#: Table 3: changing frequency at M 1.25 mm.
TABLE3 = pd.DataFrame(
    [
        (0.02, 1.25, 1.75, 6326.46, 1777.00, 45124.94),
        (0.05, 1.25, 1.75, 6067.00, 1758.03, 38278.99),
        (0.08, 1.25, 1.75, 5810.73, 1749.01, 23465.56),
        (0.10, 1.25, 1.75, 5726.50, 1740.69, 19332.34),
        (0.12, 1.25, 1.75, 5385.27, 1721.71, 16856.33),
    ],
    columns=_COLUMNS,
)

#: Table 4: changing temperature at f 0.1 Hz, M 1.25 mm.
TABLE4 = pd.DataFrame(
    [
        (0, 0.10, 1.25, 1.75, 5728.97, 1743.97, 19339.94),
        (10, 0.10, 1.25, 1.75, 5727.68, 1741.89, 19336.83),
        (20, 0.10, 1.25, 1.75, 5727.57, 1740.84, 19333.57),
        (30, 0.10, 1.25, 1.75, 5724.48, 1740.66, 19330.41),
        (40, 0.10, 1.25, 1.75, 5712.55, 1740.62, 19327.25),
    ],
    columns=["temperature_C"] + _COLUMNS,
)

#: Printed laws: variable -> parameter -> coefficients (highest power first), in MPa or MPa*s.
#: Eqs. 5.1 and 5.2 are printed in units of 1e3; they are scaled here.
PRINTED_LAWS = {
    "amplitude_mm": {  # eq. 5.1
        "eta_m_MPa_s": (4.78e3, -12.67e3, 13.92e3),
        "E_m1_MPa": (-0.04e3, -0.14e3, 1.98e3),
        "E_m2_MPa": (9.32e3, -6.22e3, 14.01e3),
    },
    "frequency_Hz": {  # eq. 5.2
        "eta_m_MPa_s": (-8.66e3, -7.34e3, 6.47e3),
        "E_m1_MPa": (-1.9e3, -0.25e3, 1.68e3),
        "E_m2_MPa": (1183e3, -477.4e3, 56.54e3),
    },
    "temperature_C": {  # eq. 5.3 (the text calls it "equation (5.9)")
        "eta_m_MPa_s": (-0.0009, 0.03692, -0.449, 5729.0),
        "E_m1_MPa": (0.0048, -0.254, 1744.0),
        "E_m2_MPa": (-0.3189, 19340.0),
    },
}

#: Printed coefficients of determination of the laws above.
PRINTED_R2 = {
    "amplitude_mm": {"eta_m_MPa_s": 0.81, "E_m1_MPa": 0.88, "E_m2_MPa": 0.94},
    "frequency_Hz": {"eta_m_MPa_s": 0.98, "E_m1_MPa": 0.99, "E_m2_MPa": 0.96},
    "temperature_C": {"eta_m_MPa_s": 0.98, "E_m1_MPa": 0.94, "E_m2_MPa": 0.91},
}

#: Which table each law was fitted to.
LAW_TABLES = {"amplitude_mm": TABLE1, "frequency_Hz": TABLE3, "temperature_C": TABLE4}

#: Section 4 identification: loading of eq. 4.1 and the identified rubber.
SECTION4 = {
    "frequency_Hz": 0.1, "amplitude_mm": 1.4, "offset_mm": 1.9,
    "E_m1_MPa": 684.6, "E_m2_MPa": 2059.7, "eta_m_MPa_s": 5487.4,
    "cord_E_f_MPa": 9735.3, "cord_eta_f_MPa_s": 683.9,
    "coincidence": 0.96, "max_error_N": 148.0,
}

#: The point shared by the three tables.
REFERENCE_POINT = {"amplitude_mm": 1.25, "frequency_Hz": 0.10, "temperature_C": 20.0}

#: Range of each variable covered by the tables.
LAW_DOMAIN = {"amplitude_mm": (0.75, 1.5), "frequency_Hz": (0.02, 0.12), "temperature_C": (0.0, 40.0)}
