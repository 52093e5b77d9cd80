"""The one report renderer: HTML and Markdown from Jinja2 templates, numbers rounded to their errors.

Used by :mod:`analysis.report` (``report.html`` / ``report.md``) and
:mod:`validation.compare` (``comparison.html`` / ``comparison.md``). The Python side builds
the content as plain objects (:class:`Table`, :class:`Figure`, :class:`Section`, strings);
the templates (``analysis/templates/*.j2``, plus the caller's own template folder) lay it
out. HTML is self-contained: CSS inline, figures embedded as ``data:`` URIs, no links
outside the page.

* :func:`format_value` is the one way a number is written: with an error, the error to one
  or two significant figures and the value to the same decimal place; without one, four
  significant figures; scientific notation (``× 10ⁿ``) for very large or small magnitudes.
* :func:`label` is the one way a key is named (:data:`analysis.labels.LABELS`; unknown keys
  are humanised, never dropped).
* :func:`kv_table`, :func:`columns_table` render any result dict generically (a value and
  its standard error share one cell); :func:`scene_view` shows a stored TOML scene.
"""

from __future__ import annotations

import base64
import math
import re
import struct
from dataclasses import dataclass, field
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np

from analysis.labels import ERRORS, KINDS, LABELS, SECTIONS

__all__ = ["format_value", "format_quantity", "label", "humanize", "error_key", "Cell", "Table",
           "Figure", "Section", "kv_table", "columns_table", "scene_view", "figure", "render",
           "TEMPLATES", "verdict_class", "json_safe", "flatten"]

TEMPLATES = Path(__file__).with_name("templates")


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested settings dict (a parsed scene) as one level of dotted keys: {"a": {"b": 1}} ->
    {"a.b": 1}, for listing the settings in which two runs differ."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def json_safe(o):
    """``o`` as JSON can hold it: non-finite floats as None (JSON has no NaN), numpy scalars as
    Python numbers, tuples as lists, keys as strings; through dicts and lists. The one cleaner
    of every JSON the suite writes (report, comparison, sweep)."""
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return None if not math.isfinite(float(o)) else float(o)
    return o

_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
SCI_ABOVE = 1e5   # |x| at or above: scientific notation
SCI_BELOW = 1e-4  # 0 < |x| below: scientific notation


# ------------------------------------------------------------------------------ numbers
def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _dec(x: float) -> Decimal:
    return Decimal(repr(float(x)))  # the shortest decimal that round-trips, not the binary expansion


def _fixed(d: Decimal) -> str:
    s = format(d, "f")
    if s.startswith("-") and not s.strip("-0."):
        s = s[1:]  # no "-0.00"
    return s


def _strip(s: str) -> str:
    return s.rstrip("0").rstrip(".") if "." in s else s


def _sci(mantissa: str, exponent: int) -> str:
    return f"{mantissa} × 10{str(exponent).translate(_SUPERSCRIPT)}"


def _plain(x: float, digits: int) -> str:
    """A value without an error: ``digits`` significant figures, trailing zeros dropped."""
    if x == 0:
        return "0"
    if x == int(x) and abs(x) < SCI_ABOVE:
        return str(int(x))
    d = _dec(x)
    e = d.adjusted()
    if abs(x) >= SCI_ABOVE or abs(x) < SCI_BELOW:
        m = d.scaleb(-e).quantize(Decimal(1).scaleb(1 - digits), ROUND_HALF_UP)
        if abs(m) >= 10:  # 9.9996 -> 10.00: one more power of ten
            m, e = (m / 10).quantize(Decimal(1).scaleb(1 - digits), ROUND_HALF_UP), e + 1
        return _sci(_strip(_fixed(m)), e)
    q = min(0, e - digits + 1)
    return _strip(_fixed(d.quantize(Decimal(1).scaleb(q), ROUND_HALF_UP)))


def _error_place(err: Decimal) -> int:
    """The decimal exponent to which a positive error (and its value) is rounded: the error
    keeps two significant figures when its leading digit is 1 or 2 (also when rounding
    carries it to 10...), else one."""
    e = err.adjusted()
    two = err.scaleb(-e).quantize(Decimal("0.1"), ROUND_HALF_UP)
    if two >= 10:
        return e                  # 9.96 -> 10: "0.10", two figures
    if two < 3:
        return e - 1              # 1.0 .. 2.9: two figures
    return e                      # 3 .. 9: one figure (9.5 .. 9.9 round to "10" there: two figures)


def _pair(x: Decimal, err: Decimal) -> tuple[str, str]:
    q = Decimal(1).scaleb(_error_place(err))
    return _fixed(x.quantize(q, ROUND_HALF_UP)), _fixed(err.quantize(q, ROUND_HALF_UP))


def format_value(x, err=None, *, digits: int = 4) -> str:
    """``x`` (± ``err``) as a referee reads it.

    With a finite, nonzero error: the error to 1-2 significant figures (two when its
    leading digit is 1 or 2), the value to the same decimal place: ``format_value(122.314,
    0.0532114) == "122.31 ± 0.05"``. Magnitudes of 1e5 and more, or below 1e-4, share one
    power of ten: ``"(1.2346 ± 0.0012) × 10⁵"``. An error of 0 is written ``± 0`` after the
    value; an unknown error (NaN) ``± n/a``; an infinite one ``± inf``. Without an error:
    ``digits`` significant figures (trailing zeros dropped; integers exactly). None is
    "n/a", NaN "NaN", booleans "yes" / "no".
    """
    if x is None:
        return "n/a"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if not _is_number(x):
        return str(x)
    if isinstance(x, (int, np.integer)) and err is None:
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if err is None:
        return _plain(x, digits)
    if not _is_number(err):
        raise TypeError(f"format_value: the error must be a number or None, got {err!r}")
    err = abs(float(err))
    if math.isnan(err):
        return f"{_plain(x, digits)} ± n/a"
    if math.isinf(err):
        return f"{_plain(x, digits)} ± inf"
    if err == 0:
        return f"{_plain(x, digits)} ± 0"
    scale = max(abs(x), err)
    if scale >= SCI_ABOVE or scale < SCI_BELOW:
        e = _dec(scale).adjusted()
        m, s = _pair(_dec(x).scaleb(-e), _dec(err).scaleb(-e))
        if abs(Decimal(m)) >= 10:  # rounding carried the mantissa to 10: one more power
            e += 1
            m, s = _pair(_dec(x).scaleb(-e), _dec(err).scaleb(-e))
        return f"({m} ± {s}) × 10{str(e).translate(_SUPERSCRIPT)}"
    m, s = _pair(_dec(x), _dec(err))
    return f"{m} ± {s}"


def format_quantity(key: str, value, err=None) -> str:
    """``value`` (± ``err``) of the quantity ``key``, in the way :data:`KINDS` names for it."""
    kind = KINDS.get(key)
    if kind == "percent" and _is_number(value) and math.isfinite(float(value)):
        e = None if err is None or not _is_number(err) else 100.0 * float(err)
        return format_value(100.0 * float(value), e, digits=3) + " %"
    if kind in ("p", "z") and err is None:
        return format_value(value, digits=2)
    return format_value(value, err)


# ------------------------------------------------------------------------------ labels
_WORDS = {"se": "standard error", "err": "error", "phi": "φ", "eps": "ε", "ks": "KS", "n": "number of",
          "a": "(A)", "b": "(B)", "chi2": "χ²", "acf": "autocorrelation", "tau": "τ", "ci": "CI",
          "ke": "kinetic energy", "lo": "lower", "hi": "upper", "max": "largest", "min": "smallest"}


def humanize(key: str) -> str:
    """A readable name for a key no entry of :data:`LABELS` names (never the raw snake_case)."""
    words = [w for w in re.split(r"[_\s]+", str(key)) if w]
    out = []
    for i, w in enumerate(words):
        if w == "n" and i > 0:
            out.append("n")
        elif w in ("a", "b") and i != len(words) - 1:
            out.append(w)
        elif w == "star" and out and out[-1] == "ε":
            out[-1] = "ε*"
        elif w == "value" and out and out[-1] == "p":
            out[-1] = "p-value"
        else:
            out.append(_WORDS.get(w.lower(), w))
    return " ".join(out)


def _cap(text: str) -> str:
    """Sentence case for a row heading: the first word capitalised when it is a plain lower-case
    word of two letters or more (never a symbol: e₀, c(α), p-value keep their case)."""
    first = text.split(" ", 1)[0].split("-", 1)[0]
    if len(first) >= 2 and first.isascii() and first.isalpha() and first.islower():
        return text[:1].upper() + text[1:]
    return text


def label(key, context: str | None = None) -> str:
    """The label of ``key``: :data:`LABELS` under ``context.key`` first, then ``key``, else humanised."""
    k = str(key)
    if context:
        parts = context.split(".")
        n = len(parts)
        for size in range(n, 0, -1):  # the most specific context first: a.b.k, then a.k, b.k, ...
            for i in range(n - size + 1):
                q = ".".join(parts[i:i + size]) + "." + k
                if q in LABELS:
                    return LABELS[q]
    if k in LABELS:
        return LABELS[k]
    return humanize(k)


def error_key(key: str, d: dict) -> str | None:
    """The key of ``d`` that holds the standard error of ``d[key]``, if any."""
    cands = [ERRORS.get(key)] + [key + s for s in ("_se", "_err", "_error", "_stderr")]
    if key.startswith("mean_"):
        cands.append("se_" + key[5:])
    for c in cands:
        if c and c in d and c != key and (d[c] is None or _is_number(d[c])):
            return c
    return None


def _is_error_key(key: str, d: dict) -> bool:
    """``key`` is the error of another key of ``d`` (so shown in that key's cell)."""
    return any(error_key(k, d) == key for k in d if k != key)


# ------------------------------------------------------------------------------ tables
_OK = {"converged", "ergodic", "linear", "holds", "yes", "agree", "pass", "passes"}
_BAD = {"never converges", "nonergodic", "nonlinear", "fails", "no", "disagree", "fail"}
_UNSURE = {"cannot tell", "untested", "n/a", "inconclusive"}


def verdict_class(text) -> str:
    """CSS class of a verdict word: ok, bad, unsure or ''."""
    t = str(text).strip().lower()
    if t in _OK:
        return "ok"
    if t in _BAD:
        return "bad"
    if t in _UNSURE:
        return "unsure"
    return ""


@dataclass
class Cell:
    text: str
    cls: str = ""          # css class: ok / bad / unsure / num / text
    title: str = ""        # hover text (HTML only)

    def __str__(self):
        return self.text


@dataclass
class Table:
    """A table of formatted cells; the first column is the row heading."""

    columns: list
    rows: list                       # list[list[Cell]]
    caption: str = ""
    notes: list = field(default_factory=list)   # (heading, text) shown below the table, once
    wide: bool = False               # scroll horizontally, sticky first column
    id: str = ""                     # anchor (the contents list links to it)

    def __post_init__(self):
        self.rows = [[c if isinstance(c, Cell) else Cell(str(c)) for c in r] for r in self.rows]
        self.columns = [str(c) for c in self.columns]

    @property
    def numeric(self) -> list:
        """Per column: most of its cells are numbers (its heading is right-aligned)."""
        out = []
        for j in range(len(self.columns)):
            cells = [r[j] for r in self.rows if j < len(r)]
            num = sum(c.cls.split(" ")[0] == "num" for c in cells)
            out.append(j > 0 and bool(cells) and num * 2 >= len(cells))
        return out


VERDICT_KEYS = ("verdict", "holds")  # coloured; other booleans are plain yes / no


def _cell(key, value, err=None) -> Cell:
    text = _value_text(key, value, err)
    if key in VERDICT_KEYS:
        return Cell(text, verdict_class(text) or "text")
    numbers = isinstance(value, (list, tuple)) and value and all(_is_number(v) for v in value)
    if _is_number(value) or value is None or isinstance(value, (bool, np.bool_)) or numbers:
        return Cell(text, "num")  # right-aligned, one line
    return Cell(text, "text")


def _value_text(key, value, err=None) -> str:
    if isinstance(value, (list, tuple)):
        if value and all(_is_number(v) for v in value):
            if len(value) == 2 and key in ("range", "overlap", "crossover", "taps_compared"):
                return f"{format_value(value[0])} – {format_value(value[1])}"
            if key == "box_lengths":
                return " × ".join(format_value(v) for v in value)
            return ", ".join(format_value(v) for v in value)
        return ", ".join(_value_text(key, v) for v in value) if value else "none"
    if isinstance(value, dict):
        return "; ".join(f"{label(k)}: {_value_text(k, v)}" for k, v in value.items()) or "none"
    if isinstance(value, (bool, np.bool_)) or value is None:
        return format_value(value)
    if _is_number(value):
        return format_quantity(key, value, err)
    return str(value)


def _flatten(d: dict, context: str | None, prefix: str = "", skip=(), labels=None):
    """(key, label, value, err) of every shown entry of ``d``: nested dicts flattened (their
    labels joined with ' · '), errors paired with their values. ``labels`` overrides
    :func:`label` for some keys (e.g. names that depend on the data)."""
    labels = labels or {}
    for k, v in d.items():
        if k in skip or _is_error_key(k, d):
            continue
        own = labels[k] if k in labels else label(k, context)
        if isinstance(v, dict) and v:  # a nested dict: its rows, prefixed by its label (if any)
            yield from _flatten(v, f"{context}.{k}" if context else k, " · ".join(x for x in (prefix, own) if x),
                                labels=labels)
            continue
        lab = " · ".join(x for x in (prefix, own) if x)
        ek = error_key(k, d)
        yield k, lab, v, (d[ek] if ek else None)


LONG_TEXT = 70  # characters: strings longer than this leave the table and are stated below it


def kv_table(d: dict, *, context: str | None = None, skip=(), caption: str = "",
             columns=("quantity", "value"), id: str = "", labels=None) -> Table:
    """A two-column table (quantity, value) of any dict; long texts stay in the table, values
    left-aligned (a column of unlike quantities)."""
    rows = []
    for k, lab, v, e in _flatten(d, context, skip=skip, labels=labels):
        c = _cell(k, v, e)
        rows.append([Cell(_cap(lab), "key"), Cell(c.text, "val" if c.cls in ("num", "text") else c.cls)])
    return Table(list(columns), rows, caption=caption, id=id)


def columns_table(records: dict, *, context: str | None = None, skip=(), caption: str = "",
                  corner: str = "quantity", long_text: int = LONG_TEXT, order=(), id: str = "",
                  labels=None) -> Table:
    """Rows = quantities, columns = records ({heading: dict}), e.g. one column per amplitude.

    Every key any record has is a row (``order`` first, then as they first appear); a value
    whose text is longer than ``long_text`` in any record (a criterion, a long list) leaves
    the table and is stated below it, once when every record says the same."""
    heads = list(records)
    flat = {h: {lab: (k, v, e) for k, lab, v, e in _flatten(r, context, skip=skip, labels=labels)}
            for h, r in records.items()}
    labels_in_order: list = []
    for h in heads:
        for lab in flat[h]:
            if lab not in labels_in_order:
                labels_in_order.append(lab)
    first = [(labels or {}).get(k) or label(k, context) for k in order]
    labels_in_order = [x for x in first if x in labels_in_order] + [x for x in labels_in_order if x not in first]
    rows, notes = [], []
    for lab in labels_in_order:
        vals = {h: flat[h].get(lab) for h in heads}
        texts = {h: _value_text(v[0], v[1], v[2]) for h, v in vals.items() if v is not None}
        if any(len(t) > long_text for t in texts.values()):  # a paragraph, or a long list of numbers
            distinct = list(dict.fromkeys(texts.values()))
            if len(distinct) == 1 and len(texts) == len(heads):  # every record says the same
                notes.append((_cap(lab), distinct[0]))
            else:
                notes += [(f"{_cap(lab)} ({h})", t) for h, t in texts.items()]
            continue
        row = [Cell(_cap(lab), "key")]
        for h in heads:
            v = vals[h]
            row.append(Cell("—", "num") if v is None else _cell(*v))
        rows.append(row)
    return Table([corner] + heads, rows, caption=caption, notes=notes, wide=len(heads) > 5, id=id)


# ------------------------------------------------------------------------------ the scene
def _parse_toml(text: str):
    try:
        try:
            import tomllib
        except ImportError:  # Python 3.10
            import tomli as tomllib
        return tomllib.loads(text)
    except Exception:  # noqa: BLE001 - not TOML: the raw text is shown instead
        return None


def _join(items) -> str:
    return ", ".join(format_value(x) for x in items)


def _glance(s: dict) -> dict:
    """The facts a referee asks for first, from a parsed scene ({label: text}); missing ones left out."""
    g: dict = {}
    sysd, res, tap = s.get("system", {}), s.get("restitution", {}), s.get("tapping", {})
    st, ens, traj = s.get("settling", {}), s.get("ensemble", {}), s.get("trajectory")
    if "n_particles" in sysd:
        g["spheres N"] = format_value(sysd["n_particles"])
    if res:
        params = ", ".join(f"{k} = {format_value(v)}" for k, v in res.items() if k != "law")
        g["restitution law"] = f"{res.get('law', '?')}" + (f" ({params})" if params else "")
    if st or tap:
        rule = st.get("rule", "not recorded (the scene has no [settling] table)" if not st else "?")
        params = ", ".join(f"{label(k, 'scene.settling')} {format_value(v)}" for k, v in st.items() if k != "rule")
        g["settling rule"] = rule + (f" ({params})" if params else "")
    if "interval" in tap:
        capped = st.get("rule") in ("converged", "sleep")
        g["tap interval cap" if capped else "tap interval"] = format_value(tap["interval"])
    if "amplitudes" in tap:
        g["amplitudes A"] = _join(tap["amplitudes"])
    if "replicas" in ens or "taps" in tap:
        g["replicas × taps"] = f"{format_value(ens.get('replicas'))} × {format_value(tap.get('taps'))}"
    if "seed" in ens:
        g["seed"] = format_value(ens["seed"])
    if traj:
        amps = traj.get("amplitudes")
        g["trajectory"] = (f"{format_value(traj.get('taps'))} taps"
                           + (f" at A = {_join(amps)}" if amps else "")
                           + (f", burn-in {format_value(traj['burn_in'])}" if "burn_in" in traj else ""))
    if "lammps" in s:
        lm = s["lammps"]
        g["LAMMPS contact"] = ", ".join(f"{label(k, 'scene.lammps')} {_value_text(k, v)}"
                                        for k, v in lm.items() if not isinstance(v, dict))
    return g


def scene_view(texts: dict) -> dict:
    """The stored scene(s) for a report. ``texts``: {column heading: TOML text or None}.

    Returns {"glance": Table, "tables": [Table per scene table], "raw": [(heading, text)],
    "same": all texts identical, "parsed": {heading: dict or None}}: one column per scene,
    or one column when all texts are the same; rows whose values differ are marked."""
    texts = {h: t for h, t in texts.items()}
    same = len({t for t in texts.values()}) <= 1
    heads = list(texts)[:1] if same else list(texts)
    parsed = {h: (_parse_toml(texts[h]) if texts[h] else None) for h in heads}
    value_head = "value" if same else None

    def table(rows_by_head: dict, caption: str, keyorder: list, context: str) -> Table | None:
        rows = []
        for k in keyorder:
            vals = [rows_by_head[h].get(k) for h in heads]
            texts_ = [("—" if v is None else (v if isinstance(v, str) and context == "glance"
                                               else _value_text(k, v))) for v in vals]
            differs = len(set(texts_)) > 1
            lab = k if context == "glance" else label(k, context)
            rows.append([Cell(_cap(lab), "key")] + [Cell(t, "differs" if differs else "val")
                                                   for t, v in zip(texts_, vals)])
        if not rows:
            return None
        return Table(["parameter"] + ([value_head] if value_head else heads), rows, caption=caption)

    glances = {h: (_glance(p) if p else {}) for h, p in parsed.items()}
    gkeys = list(dict.fromkeys(k for g in glances.values() for k in g))
    glance = table(glances, "The scene at a glance", gkeys, "glance")
    tables = []
    top = {h: {k: v for k, v in (p or {}).items() if not isinstance(v, dict)} for h, p in parsed.items()}
    keys = list(dict.fromkeys(k for t in top.values() for k in t))
    t = table(top, "Scene", keys, "scene")
    if t:
        tables.append(t)
    names = list(dict.fromkeys(k for p in parsed.values() for k, v in (p or {}).items() if isinstance(v, dict)))
    names = [n for n in SECTIONS if n in names] + [n for n in names if n not in SECTIONS]
    for n in names:
        sub = {h: (p or {}).get(n) or {} for h, p in parsed.items()}
        keys = list(dict.fromkeys(k for d in sub.values() for k in d))
        t = table(sub, SECTIONS.get(n, humanize(n)), keys, f"scene.{n}")
        if t:
            tables.append(t)
    raw = [(h, texts[h]) for h in heads if texts[h]]
    return {"glance": glance, "tables": tables, "raw": raw, "same": same, "parsed": parsed,
            "heads": heads}


# ------------------------------------------------------------------------------ figures
@dataclass
class Figure:
    id: str
    caption: str
    src: str          # data: URI (HTML)
    file: str         # the PNG's file name beside the report (Markdown)
    width: int | None = None
    number: int = 0   # "Figure n" (set by the report that numbers its figures)


def _png_width(data: bytes) -> int | None:
    if data[:8] != b"\x89PNG\r\n\x1a\n" or len(data) < 24:
        return None
    return struct.unpack(">I", data[16:20])[0]


def figure(png, caption: str, id: str, *, scale: float = 1.0) -> Figure:
    """A PNG file as an embedded figure (``data:image/png;base64,...``), shown at its pixel
    width times ``scale`` (never wider than the page)."""
    data = Path(png).read_bytes()
    w = _png_width(data)
    return Figure(id=id, caption=caption, src="data:image/png;base64," + base64.b64encode(data).decode("ascii"),
                  file=Path(png).name, width=None if w is None else int(round(w * scale)))


# ------------------------------------------------------------------------------ sections and templates
@dataclass
class Section:
    id: str
    title: str
    children: list = field(default_factory=list)  # [Section]
    number: int = 0                               # shown in the heading when > 0

    @property
    def heading(self) -> str:
        return f"{self.number}. {self.title}" if self.number else self.title


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", str(text).lower()).strip("-")


_ENVS: dict = {}


def _env(kind: str, dirs: tuple):
    key = (kind, dirs)
    if key not in _ENVS:
        import jinja2

        env = jinja2.Environment(
            loader=jinja2.FileSystemLoader([str(d) for d in dirs] + [str(TEMPLATES)]),
            autoescape=(kind == "html"), undefined=jinja2.StrictUndefined,
            trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
        env.filters.update(fv=format_value, label=label, md=_md_cell, slug=_slug, vclass=verdict_class)
        env.globals.update(format_value=format_value, label=label,
                           css=(TEMPLATES / "_style.css").read_text(encoding="utf-8"))
        _ENVS[key] = env
    return _ENVS[key]


def render(template: str, *, template_dirs=(), **context) -> str:
    """Render ``template`` (e.g. ``"report.html.j2"``) found in ``template_dirs`` or in
    :data:`TEMPLATES`; ``.html.j2`` templates are autoescaped, ``.md.j2`` are not."""
    kind = "html" if template.endswith(".html.j2") else "md"
    dirs = tuple(str(Path(d)) for d in template_dirs)
    text = _env(kind, dirs).get_template(template).render(**context)
    if kind == "md":  # one blank line between blocks, whatever the template's spacing
        text = re.sub(r"\n{3,}", "\n\n", text).strip() + "\n"
    return text
