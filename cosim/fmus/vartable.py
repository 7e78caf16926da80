"""Variable table of an FMU, generated from its own modelDescription.xml (Markdown).

    python -m cosim.fmus.vartable ModalCatenary.fmu            # print the table
    python -m cosim.fmus.vartable --update-doc docs/use_in_your_tool.md [FMU ...]

One row per model variable, in modelDescription order: name, causality, variability, type,
unit, start value, description.  The unit is the variable's ``unit`` (or its declared type's
unit) when the FMU declares one; our FMUs carry it at the end of the description in brackets
("... [m]"), which is then moved to the unit column ("-" = dimensionless).

``--update-doc`` rewrites, in a Markdown file, every block between the markers::

    <!-- vartable: ModalCatenary.fmu -->
    ...
    <!-- /vartable -->

with the table of that FMU (from the FMU paths given, default ``cosim.fmus.build.cached_fmus()``),
so that the documentation cannot drift from the FMUs; tests/test_ssp_export.py checks it.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from cosim.fmus.build import cached_fmus

__all__ = ["variable_rows", "markdown_table", "update_doc", "doc_tables", "MARKER_RE"]

_UNIT_RE = re.compile(r"\s*\[([^\[\]]*)\]\s*$")
MARKER_RE = re.compile(r"(<!-- vartable: (?P<fmu>[^ ]+?) -->\n)(?P<body>.*?)(<!-- /vartable -->)",
                       re.DOTALL)
COLUMNS = ("variable", "causality", "variability", "type", "unit", "start", "description")


def variable_rows(fmu_path: str | os.PathLike) -> list[dict[str, str]]:
    """The table rows (all values str) of the FMU's model variables."""
    from fmpy import read_model_description   # here: fmpy takes 0.1-0.6 s to import
    md = read_model_description(str(fmu_path), validate=False)
    types = {t.name: t for t in md.typeDefinitions}
    rows = []
    for v in md.modelVariables:
        description = (v.description or "").strip()
        unit = v.unit or (getattr(types.get(v.declaredType), "unit", None) if v.declaredType
                          else None)
        m = _UNIT_RE.search(description)
        if m:
            description = description[:m.start()].rstrip()
            unit = unit or m.group(1).strip()
        if v.start is None:
            start = ""
        elif v.type == "String":
            start = f'"{v.start}"'
        else:
            start = str(v.start)
        rows.append({"variable": v.name, "causality": v.causality or "local",
                     "variability": v.variability or "continuous", "type": v.type,
                     "unit": unit or "", "start": start, "description": description})
    return rows


def _cell(text: str, code: bool = False) -> str:
    text = text.replace("|", "\\|").replace("\n", " ")
    if code and text:
        return f"`{text}`"
    return text


def markdown_table(fmu_path: str | os.PathLike) -> str:
    """GitHub-flavoured Markdown table of the FMU's variables (ends with a newline)."""
    rows = variable_rows(fmu_path)
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "|".join("---" for _ in COLUMNS) + "|"]
    for r in rows:
        cells = [_cell(r["variable"], code=True), r["causality"], r["variability"], r["type"],
                 _cell(r["unit"]), _cell(r["start"], code=True), _cell(r["description"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def doc_tables(doc_path: str | os.PathLike) -> dict[str, str]:
    """{FMU file name: table text} of every marked block of a Markdown file."""
    text = Path(doc_path).read_text(encoding="utf-8")
    return {m.group("fmu"): m.group("body") for m in MARKER_RE.finditer(text)}


def update_doc(doc_path: str | os.PathLike, fmus: dict[str, str | os.PathLike]) -> list[str]:
    """Replace every marked block with the table of the named FMU; return the names updated.

    ``fmus``: {FMU file name (e.g. "ModalCatenary.fmu"): path}.  A marker naming an FMU not in
    ``fmus`` is a ValueError."""
    path = Path(doc_path)
    text = path.read_text(encoding="utf-8")
    done = []

    def repl(m):
        name = m.group("fmu")
        if name not in fmus:
            raise ValueError(f"{path}: marker names {name!r}; no such FMU given "
                             f"({', '.join(fmus) or 'none'})")
        done.append(name)
        return m.group(1) + markdown_table(fmus[name]) + m.group(4)

    new = MARKER_RE.sub(repl, text)
    if new != text:
        path.write_text(new, encoding="utf-8")
    return done


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.fmus.vartable",
                                     description="Markdown variable table of an FMU")
    parser.add_argument("fmu", nargs="*", help="FMU file(s); with --update-doc default: "
                        "the cached ModalCatenary.fmu and LumpedPantograph.fmu")
    parser.add_argument("--update-doc", metavar="MD",
                        help="rewrite the <!-- vartable: NAME.fmu --> blocks of this file")
    args = parser.parse_args(argv)
    if args.update_doc:
        if args.fmu:
            fmus = {Path(f).name: f for f in args.fmu}
        else:
            fmus = {p.name: p for p in cached_fmus().values()}
        names = update_doc(args.update_doc, fmus)
        print(f"{args.update_doc}: updated {', '.join(names) or 'nothing'}")
        return 0
    if not args.fmu:
        parser.error("give an FMU file (or --update-doc)")
    for i, f in enumerate(args.fmu):
        if not Path(f).is_file():
            print(f"python -m cosim.fmus.vartable: error: {f}: no such FMU file", file=sys.stderr)
            return 2
        if len(args.fmu) > 1:
            print(("\n" if i else "") + f"### {Path(f).name}\n")
        sys.stdout.write(markdown_table(f))
    return 0


if __name__ == "__main__":
    sys.exit(main())
