"""The mutation check's list (scripts/mutation_check.py) matches the source: every snippet
is found exactly once in its file, ids are unique and every named test file exists. The
check itself is long (see the README's verification section) and is not run here."""
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _module():
    spec = importlib.util.spec_from_file_location("mutation_check",
                                                  ROOT / "scripts" / "mutation_check.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_every_snippet_is_found_exactly_once():
    mc = _module()
    assert mc._check_snippets(mc.MUTATIONS) == []


def test_ids_are_unique_and_test_files_exist():
    mc = _module()
    ids = [m.id for m in mc.MUTATIONS]
    assert len(ids) == len(set(ids))
    for m in mc.MUTATIONS:
        assert m.snippet != m.replacement, m.id
        assert m.tests or m.note, m.id  # a mutation without a test says why
        for t in m.tests:
            assert (ROOT / t.split("::")[0]).is_file(), (m.id, t)
