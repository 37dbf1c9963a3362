"""The course cites the paper by its own numbering and quotes it in one recognisable form.

docs/PAPER.md lists the paper's sections, appendices, tables and figures. Every "Section N",
"Sec. N", "§N", "Appendix X", "Table N" and "Fig. N" / "Figure N" in solutions/, README.md,
docs/ and the package must be one of them (a citation of this project's documents names the
file: "docs/DESIGN.md section 6", and that section must exist). In the lessons' markdown every
quotation of the paper is a block quote ending in its source, "-- InterFuser, Section 3.3 ...",
and no other passage of three or more words stands in double quotation marks.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER_MD = ROOT / "docs" / "PAPER.md"
DESIGN_MD = ROOT / "docs" / "DESIGN.md"

# 3, 3.3, A, A.2 (no paper number starts with 0: "Table 6, 0.05" cites Table 6 alone); a number may
# carry a figure's panel letter ("4b"), a letter no more letters.
NUM = r"(?:[1-9]\d*(?:\.\d+)?(?![\d.]*\d)|[A-G](?:\.\d+)?(?!\w))"
LIST = rf"{NUM}(?:\s*(?:,|and|or|-|–|to)\s*{NUM})*"     # "2 and 3", "3.1-3.3", "A, B"
KINDS = {
    "Section": r"(?:\b[Ss]ections?|\b[Ss]ec\.|§)",
    "Appendix": r"\b(?:[Aa]ppendix|[Aa]ppendices)",
    "Table": r"\b[Tt]ables?",
    "Fig.": r"\b(?:[Ff]igs?\.|[Ff]igures?)",
}
# A citation of one of this project's documents: "docs/DESIGN.md section 6", "README.md, section 2".
DOC_REF = re.compile(r"([\w/.-]+\.md),?\s+(?:[Ss]ections?|§)\s*(" + LIST + ")")
PANEL = re.compile(r"\s*(?:\(([a-z])\)|([a-z])\b)")


def _paper_numbering() -> set[str]:
    """The citations docs/PAPER.md lists: {"Section 3.3", "Appendix B", "Table 2", "Fig. 3(b)", ...}."""
    known = set()
    for line in PAPER_MD.read_text().splitlines():
        m = re.match(r"\|\s*((?:Section|Appendix|Table|Fig\.) [0-9A-G][0-9.]*(?:\([a-z]\))?|Abstract)\s*\|", line)
        if m:
            known.add(m.group(1))
    return known


def _paper_titles() -> dict[str, set[str]]:
    """Per section or appendix: its title and its bold paragraph headings, lower case."""
    titles: dict[str, set[str]] = {}
    for line in PAPER_MD.read_text().splitlines():
        m = re.match(r"\|\s*((?:Section|Appendix) [0-9A-G][0-9.]*|Abstract)\s*\|([^|]*)\|([^|]*)\|", line)
        if m:
            names = [m.group(2)] + m.group(3).split(";")
            titles[m.group(1)] = {n.strip().lower() for n in names if n.strip()}
    return titles


def _design_sections() -> set[str]:
    return set(re.findall(r"^## (\d+)\. ", DESIGN_MD.read_text(), flags=re.M))


def _numbers(listed: str) -> list[str]:
    return re.findall(NUM, listed)


def _citation_matches(text: str) -> list[tuple[int, str, list[str]]]:
    """(position, the text as written, canonical forms) of every citation of the paper in `text`."""
    text = DOC_REF.sub(lambda m: " " * len(m.group(0)), text)   # keeps the positions
    found = []
    for kind, pattern in KINDS.items():
        for m in re.finditer(pattern + r"[ \t~]*(?:\n[ \t#>\"]*)?(" + LIST + ")", text):
            numbers, canon = _numbers(m.group(1)), []
            for number in numbers:
                if kind == "Section" and re.fullmatch(r"[A-G](\.\d+)?", number):
                    continue   # "section A" is not how this course cites an appendix
                if kind == "Fig." and number == numbers[-1]:
                    panel = PANEL.match(text[m.end():m.end() + 4])
                    letter = panel and (panel.group(1) or panel.group(2))
                    canon.append(f"Fig. {number}" + (f"({letter})" if letter else ""))
                else:
                    canon.append(f"{kind} {number}")
            found.append((m.start(), m.group(0), canon))
    return found


def citations(text: str) -> list[tuple[str, str]]:
    """Every citation of the paper in `text`, as (canonical form, the text as written)."""
    return [(c, written) for _, written, canon in _citation_matches(text) for c in canon]


def doc_refs(text: str) -> list[tuple[str, str]]:
    """Citations of docs/DESIGN.md's numbered sections: (number, the text as written)."""
    return [(n, m.group(0)) for m in DOC_REF.finditer(text) if m.group(1).endswith("DESIGN.md")
            for n in _numbers(m.group(2))]


def _notebook_cells(path: Path) -> list[tuple[str, str]]:
    nb = json.loads(path.read_text())
    return [(c["cell_type"], "".join(c["source"])) for c in nb["cells"]]


def cited_texts() -> list[tuple[str, str]]:
    """(where, text) for every file whose citations must hold."""
    out = []
    for nb in sorted((ROOT / "solutions").glob("*.ipynb")):
        for i, (_, src) in enumerate(_notebook_cells(nb)):
            out.append((f"{nb.relative_to(ROOT)} cell {i}", src))
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
                 *sorted((ROOT / "interfuser_lite").rglob("*.py"))]:
        text = path.read_text()
        if path == DESIGN_MD:
            # DESIGN.md cites its own sections in lower case: "(sections 2 and 3)".
            text = re.sub(r"\b(sections?)\s+(" + LIST + ")", r"DESIGN.md \1 \2", text)
        out.append((str(path.relative_to(ROOT)), text))
    return out


def test_every_citation_is_in_the_papers_numbering():
    known = _paper_numbering()
    assert {"Section 3.3", "Appendix B", "Table 2", "Table 6", "Fig. 3(b)"} <= known, "docs/PAPER.md lost its tables"
    wrong = [f"{where}: {written!r} -> {canon}" for where, text in cited_texts()
             for canon, written in citations(text) if canon not in known]
    assert not wrong, ("citations the paper does not have (its numbering: docs/PAPER.md):\n" + "\n".join(wrong))


def test_every_design_section_cited_exists():
    sections = _design_sections()
    assert {"1", "6", "9"} <= sections
    wrong = [f"{where}: {written!r}" for where, text in cited_texts()
             for number, written in doc_refs(text) if number not in sections]
    assert not wrong, "docs/DESIGN.md has no such section:\n" + "\n".join(wrong)


# What a citation beside these words must point at: the paper's ablations are its Tables 2 and 3, the
# safety factor is Fig. 4, the attention figure Fig. 3(b) (and Fig. 6), the controller and its parts
# Section 3.3 and its programme Appendix B. A wrong but existing number ("Tables 3 and 4") fails here.
TOPICS = [
    (r"ablation|reproduc", "Table", {"Table 2", "Table 3"}),
    (r"sensor inputs|focus view", "Table", {"Table 2"}),
    (r"No safety contrl|no safety controller|No attn btw views|mask|embd|embedding|Concatenated input", "Table",
     {"Table 3"}),
    (r"safety[ -]factor", "Fig.", {"Fig. 4"}),
    (r"attention|attend", "Fig.", {"Fig. 3", "Fig. 3(b)", "Fig. 6"}),
    (r"mind map", "Fig.", {"Fig. 1", "Fig. 3", "Fig. 3(a)", "Fig. 5"}),
    (r"two criteria|tracker|emergency stop|safety controller|desired speed", "Section",
     {"Section 1", "Section 3", "Section 3.3", "Section 4.3"}),
    (r"linear programm|desired[- ]speed", "Appendix", {"Appendix B"}),
    (r"weight decay|learning rate|warm-up", "Appendix", {"Appendix C"}),
]


def topic_problems(text: str) -> list[str]:
    """Citations that exist but point at the wrong part of the paper for the words nearest them."""
    problems = []
    for sentence in re.split(r"(?<=[.!?;:])\s+(?=[A-Z`*(\[])|\n\s*\n|\n\s*[-#] |\|", text):
        matches = _citation_matches(sentence)
        for words, kind, allowed in TOPICS:
            for topic in re.finditer(words, sentence, flags=re.I):
                near = [(abs(pos - topic.start()), written, canon) for pos, written, canon in matches
                        if canon and canon[0].startswith(kind) and abs(pos - topic.start()) <= 80]
                if near:
                    _, written, canon = min(near)
                    problems += [f"{written!r} beside {topic.group(0)!r} (expected one of {sorted(allowed)}): "
                                 f"{' '.join(sentence.split())[:120]!r}" for c in canon if c not in allowed]
    return problems


def test_citations_point_at_the_right_part_of_the_paper():
    wrong = [f"{where}: {p}" for where, text in cited_texts() if not where.startswith("docs/PAPER.md")
             for p in topic_problems(text)]
    assert not wrong, "\n".join(wrong)


QUOTE_SOURCE = re.compile(r"^-- InterFuser, (.+)$")


def _blockquotes(markdown: str) -> list[list[str]]:
    blocks, current = [], []
    for line in markdown.splitlines() + [""]:
        if line.startswith(">"):
            current.append(line[1:].strip())
        elif current:
            blocks.append(current)
            current = []
    return blocks


def _outside_quotes(markdown: str) -> str:
    text = "\n".join(line for line in markdown.splitlines() if not line.startswith(">"))
    text = re.sub(r"```.*?```", " ", text, flags=re.S)
    text = re.sub(r"`[^`]*`", " ", text)
    text = re.sub(r"\$\$.*?\$\$", " ", text, flags=re.S)
    return re.sub(r"\$[^$]*\$", " ", text)


def quotation_problems(markdown: str) -> list[str]:
    """What is wrong with the quotations of one markdown cell (empty when nothing is)."""
    known, titles, problems = _paper_numbering(), _paper_titles(), []
    for block in _blockquotes(markdown):
        body = [line for line in block if line]
        source = QUOTE_SOURCE.match(body[-1]) if body else None
        quote = " ".join(body[:-1]).strip()
        if not source or not (quote.startswith('"') and quote.endswith('"')):
            problems.append(f"a block quote that is not '> \"...\"' ending in '> -- InterFuser, <where>': {block[:1]}")
            continue
        where = source.group(1)
        cited = citations(where)
        if not cited and not where.startswith("Abstract"):
            problems.append(f"a quotation's source names no part of the paper: {where!r}")
        for canon, written in cited:
            if canon not in known:
                problems.append(f"a quotation's source {written!r} is not in docs/PAPER.md")
        for m in re.finditer(r"((?:Section|Appendix) [0-9A-G][0-9.]*) \*([^*]+)\*", where):
            if m.group(1) in titles and m.group(2).strip().lower() not in titles[m.group(1)]:
                problems.append(f"{m.group(1)} has no heading {m.group(2)!r} (docs/PAPER.md lists its headings)")
    for m in re.finditer(r'"([^"]*)"', _outside_quotes(markdown)):
        if len(m.group(1).split()) >= 3:
            problems.append(f"a quoted passage outside a block quote (quote the paper as '> \"...\"' "
                            f"with its source, or set a name in italics): {m.group(0)[:80]!r}")
    return problems


def test_quotations_in_the_lessons_are_block_quotes_with_their_source():
    problems = []
    for nb in sorted((ROOT / "solutions").glob("*.ipynb")):
        for i, (kind, src) in enumerate(_notebook_cells(nb)):
            if kind == "markdown":
                problems += [f"{nb.name} cell {i}: {p}" for p in quotation_problems(src)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("text, expected", [
    ("the paper's Tables 3 and 4", ["Table 3", "Table 4"]),
    ("(Section 3.4, Fig. 5 (b))", ["Section 3.4", "Fig. 5(b)"]),
    ("paper figure 4b", ["Fig. 4(b)"]),
    ("Sections 3.1-3.3 and appendix C", ["Section 3.1", "Section 3.3", "Appendix C"]),
    ("docs/DESIGN.md section 6 and §4.3", ["Section 4.3"]),
])
def test_citations_are_found_in_any_spelling(text, expected):
    assert sorted(c for c, _ in citations(text)) == sorted(expected)


def test_wrong_numbers_and_loose_quotes_are_caught():
    known = _paper_numbering()
    assert {"Section 3.4", "Table 7", "Fig. 5(b)", "Appendix H"}.isdisjoint(known)
    assert quotation_problems('> "the agents behaves more conservatively"\n>\n> -- InterFuser, Section 3.4 *Ablation*')
    assert quotation_problems('> "words"\n>\n> -- InterFuser, Section 4.3 *Visualization*')
    assert quotation_problems('> "words" without a source')
    assert quotation_problems('The paper says "queries on the left look left" here.')
    assert not quotation_problems('> "words"\n>\n> -- InterFuser, Section 4.3 *Sensor inputs*; Table 2')
    assert topic_problems("the paper's ablation tables (its Tables 3 and 4)")
    assert topic_problems("the emergency stop (paper Section 3.2)")
    assert not topic_problems("the paper's ablation tables (its Tables 2 and 3) and Table 6's weights.")
