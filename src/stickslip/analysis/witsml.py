"""WITSML 1.4.1 time logs as a log table (stickslip.analysis.logs): one ``log`` object of a
``logs`` document, its ``logData`` rows the columns, named by their mnemonics. Parsed by
defusedxml with document types refused, so that no entity is ever expanded."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .logs import _Table, _fail, _non_numeric


def _xml_text(el, tag, ns):
    x = el.find(f"w:{tag}", ns)
    return None if x is None or x.text is None else x.text.strip()


def witsml_table(path: Path) -> _Table:
    """A WITSML 1.4.1 time log: one ``log`` whose ``logData`` rows (``data``, comma
    separated in the order of ``mnemonicList``) are the columns, named by their mnemonics,
    with ``unitList`` (else each ``logCurveInfo``'s ``unit``) as the file's units and
    ``nullValue`` as NaN. Parsed by defusedxml: a document type, an entity or an external
    reference is refused, not expanded."""
    import io

    import pandas as pd
    from defusedxml import DefusedXmlException
    from defusedxml.ElementTree import ParseError, parse

    try:
        root = parse(str(path), forbid_dtd=True).getroot()
    except DefusedXmlException as e:
        _fail(path, "declares a document type or entities, which a WITSML log does not need "
                    "and which are refused", e)
    except ParseError as e:
        _fail(path, "is not a well-formed XML document", e)
    uri = root.tag[1:].split("}")[0] if root.tag.startswith("{") else ""
    ns = {"w": uri}
    logs = root.findall("w:log", ns) if root.tag.endswith("logs") else [root]
    if len(logs) != 1 or not logs[0].tag.endswith("log"):
        _fail(path, f"holds {len(logs)} WITSML log objects; one per file is read")
    log = logs[0]
    kind = (_xml_text(log, "indexType", ns) or "").lower()
    if kind and kind not in ("date time", "elapsed time"):
        _fail(path, f"is a WITSML log indexed by {kind!r}; a time log (indexType 'date time' "
                    "or 'elapsed time') is read")
    data = log.find("w:logData", ns)
    names = (_xml_text(data, "mnemonicList", ns) or "").split(",") if data is not None else []
    names = [n.strip() for n in names]
    if not names or not names[0]:
        _fail(path, "has no logData with a mnemonicList")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        _fail(path, f"names the mnemonic {dup!r} twice in its mnemonicList")
    rows = "\n".join(d.text.strip() for d in data.findall("w:data", ns) if d.text)
    if not rows:
        _fail(path, "has a logData without data rows")
    fields = rows.split("\n", 1)[0].count(",") + 1
    if fields != len(names):
        _fail(path, f"has logData rows of {fields} values for the {len(names)} mnemonics of "
                    "its mnemonicList")
    units = (_xml_text(data, "unitList", ns) or "").split(",")
    curves = {_xml_text(c, "mnemonic", ns): c for c in log.findall("w:logCurveInfo", ns)}
    file_units, nulls = {}, {}
    for i, n in enumerate(names):
        u = units[i].strip() if i < len(units) else ""
        c = curves.get(n)
        u = u or (_xml_text(c, "unit", ns) if c is not None else "") or ""
        listed = _xml_text(c, "unit", ns) if c is not None else None
        if u and listed and listed != u:
            _fail(path, f"gives curve {n!r} the unit {u!r} in unitList and {listed!r} in its "
                        "logCurveInfo")
        if u:
            file_units[n] = u
        null = (_xml_text(c, "nullValue", ns) if c is not None else None) or \
            _xml_text(log, "nullValue", ns)
        if null:
            nulls[n] = null

    try:
        frame = pd.read_csv(io.StringIO(rows), header=None, names=names, dtype=str,
                            keep_default_na=False, engine="c")
    except (ValueError, pd.errors.ParserError) as e:
        _fail(path, "has logData rows that do not match its mnemonicList", e)
    starts = {}

    def read(cols):
        out = {}
        for c in cols:
            col = frame[c].str.strip()
            col = col.mask((col == "") | (col == nulls.get(c, "")))
            out[c] = (np.full(col.size, np.nan) if col.isna().all()
                      else _non_numeric(path, c, col, starts))
        return out

    return _Table(names, read, file_units, starts)
