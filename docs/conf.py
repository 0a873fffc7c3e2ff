"""Sphinx configuration: `python -m sphinx -W -b html docs docs/_build/html` (the `docs` extra).

The tutorials are MyST notebooks (docs/tutorials/*.md) executed by myst-nb at every build,
so their numbers and figures are the tool's own. A public function or class of the API
reference without a docstring is a warning, hence, under ``-W``, a failed build.
"""
import re

from stickslip import __version__

project = "stickslip"
author = "the stickslip developers"
copyright = "the stickslip developers, MIT licence"
release = version = __version__

extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.mathjax", "sphinx_copybutton"]
exclude_patterns = ["_build", "analysis_example.py", "**.ipynb_checkpoints", "jupyter_execute"]
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3
nb_execution_mode = "force"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_merge_streams = True

html_theme = "furo"
html_title = f"stickslip {release}"
html_static_path = []

# every cross-reference must resolve: to a documented object of the package, or (not
# linked, there is no network at build time) to the libraries it names
nitpicky = True
nitpick_ignore_regex = [(r"py:.*", r"(numpy|np|xarray|xr|pandas|pd|scipy|dask|distributed|"
                                   r"matplotlib|pathlib|tomllib|typing|collections|"
                                   r"concurrent|numba)(\..*)?"),
                        (r"py:class", r"(optional|array_like|callable|Path|ndarray)"),
                        (r"py:class", r".*\._\w+")]   # a private class in a signature

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"undoc-members": True}


def _require_docstrings(app, doctree):
    """A public function, class or method rendered in the reference without a docstring
    warns (its description is empty)."""
    from sphinx import addnodes
    from sphinx.util import logging
    log = logging.getLogger(__name__)
    for desc in doctree.findall(addnodes.desc):
        if desc.get("domain") != "py" or desc.get("objtype") not in ("function", "class",
                                                                     "method"):
            continue
        sig = desc.next_node(addnodes.desc_signature)
        name = sig.get("fullname", "") if sig is not None else ""
        content = desc.next_node(addnodes.desc_content)
        text = content.astext().strip() if content is not None else ""
        if not name.rpartition(".")[2].startswith("_") and not text:
            log.warning(f"{sig.get('module')}.{name}: public {desc['objtype']} without a "
                        "docstring", location=desc, type="stickslip", subtype="docstring")


#: a line of a parameter table: a name (or names), two or more spaces, its description
_ENTRY = re.compile(r"^([A-Za-z_][\w, .]{0,40}?)\s{2,}(\S.*)$")


def _tables_to_definitions(app, what, name, obj, options, lines):
    """The docstrings' aligned parameter tables (``name    text`` at the docstring's own
    indentation, continued under the text) as reST definition lists: they read as plain
    text in ``help()`` and render as lists here."""
    out, i = [], 0
    while i < len(lines):
        m = _ENTRY.match(lines[i])
        if not m:
            out.append(lines[i])
            i += 1
            continue
        key, text = m.groups()
        col = len(lines[i]) - len(text)
        if out and out[-1].strip():
            out.append("")
        out += [key, "    " + text]
        i += 1
        while i < len(lines) and lines[i].strip() and len(lines[i]) - len(lines[i].lstrip()) >= col:
            out.append("    " + lines[i].strip())
            i += 1
        out.append("")
    lines[:] = out


def setup(app):
    app.connect("doctree-read", _require_docstrings)
    app.connect("autodoc-process-docstring", _tables_to_definitions)
