"""Write the README's example log: the model at 100 RPM, 245 kN (the study's string and
law), 120 s at 50 Hz with irregular sampling, 1 RPM / 100 N·m noise, 20 sensor spikes of
300 RPM, a 5 s gap, rig-style column names (Time, BitSpeed_rpm, Surface RPM, TOB [kN.m],
Torque_kNm, WOB (kN)), tab-separated.

    python docs/analysis_example.py OUT_FOLDER   # writes OUT_FOLDER/rig_log.tsv
"""
import sys
from pathlib import Path

from stickslip.analysis.synthetic import synthetic_log, write_log

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    log = synthetic_log(100.0, 245.0, noise_rpm=1.0, noise_torque=100.0, spikes=20,
                        jitter=0.5, gaps=[(50.0, 55.0)], nan_fraction=0.001, sample_rate=50.0)
    print(write_log(log, out / "rig_log.tsv", style="field"))
