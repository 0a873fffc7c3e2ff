"""Write the README's day-long surface log: the 5 km land well (examples/land_well_5km.toml)
drilled in 23 stands of about an hour each, the driller's speed and weight changing from
stand to stand (some points stick-slip, some do not), a connection between stands, as a
rig exports it: 1 Hz, ISO 8601 time stamps, Bit Depth m, Averaged RPM rpm, Average Surface
Torque kN.m, Averaged WOB kkgf, Rate of Penetration m/h and a sparse MWD stick-slip
peak-to-peak.

    python docs/rig_episodes_example.py OUT_FOLDER   # writes OUT_FOLDER/surface_day.csv
"""
import sys
from pathlib import Path

from stickslip.analysis.synthetic import rig_log, write_rig_export
from stickslip.models.parameters import Parameters

ROOT = Path(__file__).resolve().parents[1]
#: (RPM, WOB kN, drilling s, ROP m/h) per stand: 60-120 RPM stick-slip on this well at
#: these weights, 150 RPM at 150 kN after ~15 min (a slowly growing oscillation); 150 RPM at
#: 100 kN and 180 RPM do not
STANDS = [(90, 150, 3600, 28), (90, 150, 3400, 29), (150, 150, 3300, 32), (150, 100, 3500, 27),
          (120, 150, 3300, 31), (180, 150, 3200, 33), (180, 150, 3300, 32), (60, 100, 3800, 24),
          (90, 100, 3600, 26), (150, 100, 3400, 28), (150, 150, 3300, 32), (120, 200, 3000, 36),
          (180, 150, 3200, 34), (180, 150, 3300, 33), (60, 150, 3700, 25), (150, 150, 3300, 32),
          (150, 150, 3200, 33), (90, 200, 3100, 35), (180, 150, 3200, 33), (150, 100, 3500, 28),
          (120, 150, 3300, 31), (180, 100, 3200, 33), (90, 150, 3500, 28)]

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    params = Parameters.from_toml(ROOT / "examples" / "land_well_5km.toml")
    cols, _ = rig_log(STANDS, params, depth=4200.0, noise_rpm=0.5, noise_torque=150.0)
    print(write_rig_export(cols, out / "surface_day.csv", start="2026-03-04T00:00:00"))
