"""The parameter-file and calibration-file reference, generated from the code.

Two directives:

``.. clutchcal-parameters:: TABLE``
    One row per key of a parameter-file table (``driveline``, ``vehicle``,
    ``observer``, ``kalman``, ``modes``): key, type, default, unit, meaning and where
    the default comes from. Each field's ``metadata`` (``unit``, ``doc``, ``source``)
    is used where it is set; otherwise the unit and meaning come from the class
    docstring's ``Attributes`` entry (a leading ``[unit]``).

``.. clutchcal-calibration-file::``
    One row per key ``clutchcal calibrate`` writes, found by writing a calibration
    with every field set (:meth:`clutchcal.calibration.file.Calibration.to_tables`),
    with the unit and meaning of the quantity behind it.

:func:`field_rows` is also what ``tests/params/test_parameter_reference.py`` checks.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
from typing import Any

#: Parameter-file table -> the dataclass behind it.
TABLES = {"driveline": "Driveline", "vehicle": "Vehicle", "observer": "Observer",
          "kalman": "Kalman", "modes": "Modes"}


def _tables():
    from clutchcal import params

    return {t: getattr(params, c) for t, c in TABLES.items()}


def docstring_attributes(cls) -> dict[str, str]:
    """``name -> text`` of the numpydoc ``Attributes`` section of ``cls``'s docstring
    (entries ``name : text`` or ``a, b : text`` with indented continuation lines)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    m = re.search(r"^Attributes\n-+\n(.*?)(?:\n\S[^\n]*\n-+\n|\Z)", doc, re.S | re.M)
    if not m:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    for line in m.group(1).splitlines():
        head = re.match(r"^(\w[\w, ]*?) : ?(.*)$", line)
        if head and not line.startswith(" "):
            names = [n.strip() for n in head.group(1).split(",")]
            for n in names:
                out[n] = head.group(2).strip()
        elif line.strip() and names:
            for n in names:
                out[n] = (out[n] + " " + line.strip()).strip()
    return out


def _unit_of(text: str) -> tuple[str, str]:
    """(unit, text): a ``[unit]`` near the start of a docstring entry."""
    m = re.search(r"\[([^\]]+)\]", text[:60])
    return (m.group(1).strip(), text) if m else ("", text)


def _default(f: dataclasses.Field, builtin: Any = None) -> tuple[str, bool]:
    """(text, has_default)."""
    if f.default is not dataclasses.MISSING:
        return _value(f.default), True
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return _value(f.default_factory()), True       # type: ignore[misc]
    if builtin is not None:
        return f"required (built-in vehicle: {_value(getattr(builtin, f.name))})", False
    return "required", False


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def field_rows(table: str) -> list[dict[str, Any]]:
    """One dict per key of parameter-file ``table``: key, type, default, unit, doc,
    source, and which of unit, doc and source came from the field's metadata."""
    from clutchcal.params import DEFAULT_DRIVELINE, DEFAULT_VEHICLE

    cls = _tables()[table]
    builtin = {"driveline": DEFAULT_DRIVELINE, "vehicle": DEFAULT_VEHICLE}.get(table)
    documented = docstring_attributes(cls)
    rows = []
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        unit, doc = _unit_of(documented.get(f.name, ""))
        default, has_default = _default(f, builtin)
        rows.append({
            "key": f.name, "type": str(f.type), "default": default,
            "has_default": has_default,
            "unit": md.get("unit", unit), "doc": md.get("doc", doc),
            "source": md.get("source", ""),
            "from_metadata": {k for k in ("unit", "doc", "source") if k in md},
        })
    return rows


def calibration_rows() -> list[dict[str, str]]:
    """One dict per ``[table] key`` of a calibration file: table, key, unit, doc."""
    from clutchcal.calibration.file import IDENTIFIED_KEYS, Calibration

    cls = _tables()
    observer = {f.name: 1.0 + i for i, f in enumerate(dataclasses.fields(cls["observer"]))}
    # every quantity set to a distinct value, so that each written key names its field
    values = {"sensor_inertia": 101.0, "sensor_inertia_stderr": 102.0,
              "torque_constant": 103.0, "torque_constant_stderr": 104.0,
              "torque_offset": 105.0, "torque_offset_stderr": 106.0}
    cal = Calibration(**values, observer=observer,
                      observer_stderr=dict(observer),
                      driveline={k: 1.0 for k in IDENTIFIED_KEYS["driveline"]},
                      driveline_stderr={k: 1.0 for k in IDENTIFIED_KEYS["driveline"]},
                      vehicle={k: 1.0 for k in IDENTIFIED_KEYS["vehicle"]},
                      vehicle_stderr={k: 1.0 for k in IDENTIFIED_KEYS["vehicle"]})
    own = docstring_attributes(Calibration)
    own_fields = {f.name: f for f in dataclasses.fields(Calibration)}
    by_value = {v: k for k, v in values.items()}
    rows = []
    for table, keys in cal.to_tables().items():
        if table == "provenance":
            continue
        for key, v in keys.items():
            base = key.removesuffix("_stderr")
            stderr = key != base
            if table in cls:
                f = {g.name: g for g in dataclasses.fields(cls[table])}[base]
                md = dict(f.metadata)
                unit, doc = _unit_of(docstring_attributes(cls[table]).get(base, ""))
                unit, doc = md.get("unit", unit), md.get("doc", doc)
                origin = f"overrides the parameter file's ``[{table}] {base}``"
            else:
                name = by_value[v]
                md = dict(own_fields[name].metadata)
                unit, doc = _unit_of(own.get(name, ""))
                unit, doc = md.get("unit", unit), md.get("doc", doc)
                origin = f"``Calibration.{name}``"
            if stderr:
                doc = f"standard error of ``{base}``"
            rows.append({"table": table, "key": key, "unit": unit, "doc": doc,
                         "origin": origin})
    return rows


# -- Sphinx --------------------------------------------------------------------------

def _inline(text: str) -> list:
    """Docutils nodes of one cell: ````literal```` and ``:role:`target``` as literals,
    the rest as plain text (docstring markup is not parsed: ``|x|`` is an absolute
    value there, not an RST substitution)."""
    from docutils import nodes

    out = []
    for i, part in enumerate(re.split(r"(``.*?``|:[\w:]+:`[^`]*`)", " ".join(text.split()))):
        if i % 2 and part.startswith("``"):
            out.append(nodes.literal(part[2:-2], part[2:-2]))
        elif i % 2:
            target = part.split("`")[1].lstrip("~.")
            target = re.sub(r"^.*<(.*)>$", r"\1", target)
            out.append(nodes.literal(target, target))
        elif part:
            out.append(nodes.Text(part))
    return out


def _table(header: list[str], rows: list[list[str]], widths: list[int]):
    from docutils import nodes

    table = nodes.table(classes=["clutchcal-reference"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)

    def row(cells):
        r = nodes.row()
        for c in cells:
            entry = nodes.entry()
            entry += nodes.paragraph("", "", *_inline(c))
            r += entry
        return r

    head = nodes.thead()
    head += row(header)
    body = nodes.tbody()
    for cells in rows:
        body += row(cells)
    group += head
    group += body
    return table


def setup(app):
    from sphinx.util.docutils import SphinxDirective

    class Parameters(SphinxDirective):
        required_arguments = 1
        has_content = False

        def run(self):
            table = self.arguments[0]
            if table not in TABLES:
                raise self.error(f"unknown parameter table {table!r}")
            rows = [[f"``{r['key']}``", f"``{r['type']}``", f"``{r['default']}``"
                     if r["has_default"] else r["default"], r["unit"], r["doc"],
                     r["source"] or "(not recorded; see the meaning)"]
                    for r in field_rows(table)]
            return [_table(["key", "type", "default", "unit", "meaning",
                            "where the default comes from"], rows, [14, 10, 12, 8, 40, 16])]

    class CalibrationFile(SphinxDirective):
        has_content = False

        def run(self):
            rows = [[f"``[{r['table']}]``", f"``{r['key']}``", r["unit"], r["doc"],
                     r["origin"]] for r in calibration_rows()]
            return [_table(["table", "key", "unit", "meaning", "applied as"], rows,
                           [10, 20, 8, 40, 22])]

    app.add_directive("clutchcal-parameters", Parameters)
    app.add_directive("clutchcal-calibration-file", CalibrationFile)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
