"""Energy balance of stick-slip runs from the recorded series (issue 2):

    work in at the top = energy dissipated in c + work done on the rock by the bit
                         + change in stored (kinetic + spring) energy

    W_in  = ∫ T_top th0' dt          D_c = ∫ c (th0' - thb')² dt
    W_bit = -∫ T_bit thb' dt         E   = ½ I0 th0'² + ½ I thb'² + ½ k (th0 - thb)²

The integrals are Simpson sums over the recording. The residual is integration error only:
a refinement study (recording at 0.01, 0.005, 0.0025 s, which also shrinks the RK4 step)
shows it falling like h⁴, e.g. for the imposed run at 60 RPM / 245 kN over 60 s:
5.9e-7, 3e-8, 1.6e-9 of W_in (~3 MJ). The tolerances below are set from that study: at the
default recording, 3-4x each case's measured residual (see CASES), and a decrease at least
a fifth of h⁴'s as the RK4 step shrinks (a controlled run may already use a step below the
recording interval).
"""
import pytest

from stickslip.control.controllers import ControlLaw
from stickslip.core.metrics import energy_residual
from stickslip.core.metrics import energy_terms as metrics_energy_terms
from stickslip.models.parameters import Parameters
from stickslip.core.simulation import SimSettings, prepare, simulate

PARAMS = Parameters()
SETTINGS = SimSettings(duration=60.0)


def energy_terms(run, params=PARAMS):
    return metrics_energy_terms(run, params)


def residual(terms):
    return energy_residual(terms)


#: (law, rpm, wob, bound on |residual| / W_in at the default recording). Measured residuals:
#: 5.9e-7, 5.4e-7, 5.1e-8, 2.0e-7 of W_in
CASES = [(None, 60.0, 245.0, 2e-6), (None, 100.0, 300.0, 2e-6),
         (ControlLaw(kP1=1e4, kD1=100.0), 60.0, 245.0, 2e-7),
         (ControlLaw(kP1=1e4, kD1=100.0, kW=10.0, wob_source="top"), 60.0, 245.0, 8e-7)]


@pytest.mark.parametrize("control, rpm, wob, bound", CASES, ids=["imposed_60", "imposed_100",
                                                                 "s1", "s2"])
def test_energy_balance_of_a_stick_slip_run(control, rpm, wob, bound):
    res, step = {}, {}
    for si in (0.01, 0.005, 0.0025):
        run = simulate(rpm, wob, control=control, settings=SETTINGS, sample_interval=si)
        terms = energy_terms(run)
        res[si] = residual(terms)
        # the RK4 step of the recorded run (run.steps counts the unrecorded metrics run)
        cases = prepare(rpm, wob, control=control, settings=SETTINGS)
        step[si] = cases.recording(SETTINGS.duration, si)[0].dt[0]
        if si == 0.01:
            assert run.sss > 1.0                     # a stick-slip run
            coarse_terms = terms
    w_in = coarse_terms["w_in"]
    # every term matters: the residual is far below the smallest of them
    assert min(abs(x) for x in coarse_terms.values()) > 1e3 * abs(res[0.01])
    assert coarse_terms["w_bit"] > 0 and coarse_terms["d_c"] > 0
    assert abs(res[0.01]) < bound * w_in
    # integration error: shrinks like h⁴ (within a factor 5) as the RK4 step shrinks
    shrink = (step[0.01] / step[0.0025]) ** 4
    assert shrink >= 16.0
    assert abs(res[0.0025]) < abs(res[0.01]) / (shrink / 5.0)


def test_balance_detects_a_missing_term():
    """The check has teeth: dropping the damper's dissipation breaks it by orders of magnitude."""
    run = simulate(60.0, 245.0, settings=SETTINGS)
    terms = energy_terms(run)
    ok = abs(residual(terms))
    terms["d_c"] = 0.0
    assert abs(residual(terms)) > 1e4 * ok
