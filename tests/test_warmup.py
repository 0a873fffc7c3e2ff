"""``stickslip warmup``: the compositions it compiles, what its status reads from the cache,
and a run that compiles in worker processes what a later run then loads."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from stickslip.core import warmup as W
from stickslip.models.bitrock import LAWS
from stickslip.parts.controllers import field_controllers


def test_the_default_set_is_both_strings_under_every_controller_and_all_adds_every_law():
    default = W.compositions()
    names = [c.name for c in default]
    assert len(names) == len(set(names))
    tops = {"imposed", "pd", "pd-observed", *field_controllers()}
    for string in ("lumped", "chain"):
        assert {c.top for c in default if c.string == string} == tops
    assert {c.law for c in default} == {"tanh_rational"}
    assert "chain/tanh_rational/imposed/implicit" in names  # the chain's auto choice
    assert "lumped/tanh_rational/ztorque/imex" in names
    # a field controller on a chain: auto takes RODAS3; --all adds the --integrator choices
    assert {c.stepper for c in default if c.string == "chain" and c.top == "pi"} == \
        {"implicit"}
    # the observer on a chain: RODAS3 with its states; RK4 with --all
    assert {c.stepper for c in default if c.string == "chain" and c.top == "pd-observed"} \
        == {"implicit"}
    assert {c.stepper for c in W.compositions(every=True)
            if c.string == "chain" and c.top == "pd-observed"} == {"implicit", "rk4"}
    assert {c.stepper for c in W.compositions(every=True)
            if c.string == "chain" and c.top == "pi"} == {"rk4", "imex", "implicit"}
    assert {c.stepper for c in default if c.string == "lumped" and c.top == "pi"} == \
        {"rk4", "imex"}
    every = W.compositions(every=True)
    assert {c.law for c in every} == set(LAWS)
    assert set(names) < {c.name for c in every}
    assert "chain/exponential/pd/rk4" in {c.name for c in every}  # --integrator rk4
    assert {c.name for c in W.compositions(law="viscous")} == \
        {n.replace("tanh_rational", "viscous") for n in names}


@pytest.mark.slow
def test_a_run_compiles_in_workers_and_the_status_reads_it_back(tmp_path, monkeypatch):
    monkeypatch.setenv("STICKSLIP_CACHE_DIR", str(tmp_path))
    two = [W.Composition("lumped", "viscous", "imposed", "rk4"),
           W.Composition("lumped", "viscous", "pd", "rk4")]
    monkeypatch.setattr(W, "compositions", lambda every=False, law=None: two)
    before = W.status()
    assert before["missing"] == [c.name for c in two] and before["compiled"] == []
    seen = []
    done = W.run(workers=2, on_done=lambda item, k, n: seen.append((item["name"], k, n)))
    assert sorted(d["name"] for d in done) == sorted(c.name for c in two)
    assert not any(d["cached"] for d in done) and all(d["seconds"] > 0 for d in done)
    assert [(k, n) for _, k, n in seen] == [(1, 2), (2, 2)]
    after = W.status()
    assert after["compiled"] == [c.name for c in two] and after["missing"] == []
    assert after["cache_dir"].startswith(str(tmp_path))
    again = W.run(workers=1)
    assert all(d["cached"] for d in again)


def test_status_from_the_command_line_is_the_api_status(tmp_path):
    env = {"STICKSLIP_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "stickslip.cli", "warmup", "--status", "--json"],
                         capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, **env})
    s = json.loads(out.stdout)
    assert s["compiled"] == [] and s["missing"] == [c.name for c in W.compositions()]
    assert s["cache_dir"].startswith(str(tmp_path))
