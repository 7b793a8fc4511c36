"""Tests of adr1.viz.report: escaping, figure paths, table formatting, anchors, atomic writing."""

from __future__ import annotations

import shutil
from html.parser import HTMLParser
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from adr1.viz.report import (
    NOT_AVAILABLE,
    Column,
    Figure,
    Section,
    Table,
    render_html,
    rows_from_results,
    write_html_report,
)


class Collect(HTMLParser):
    """Every tag's attributes, and the text inside <strong>, <td> and <th>."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.stack: list[str] = []
        self.strong: list[str] = []
        self.cells: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag not in ("br", "img", "meta"):
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        while self.stack and self.stack.pop() != tag:
            pass

    def handle_data(self, data: str) -> None:
        if "strong" in self.stack:
            self.strong.append(data)
        if self.stack and self.stack[-1] in ("td", "strong") and "td" in self.stack:
            self.cells.append(data)

    def attrs(self, tag: str, name: str) -> list[str]:
        return [a[name] for t, a in self.tags if t == tag and a.get(name) is not None]  # type: ignore[misc]


def parse(text: str) -> Collect:
    p = Collect()
    p.feed(text)
    return p


def png(path: Path, h: int = 12, w: int = 20) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.full((h, w, 3), 200, dtype=np.uint8), extension=".png")
    return path


def test_text_is_escaped_everywhere(tmp_path: Path) -> None:
    evil = '<script>alert("x")</script>'
    fig = png(tmp_path / "a.png")
    section = Section(
        title=evil,
        text=f"first {evil}\nsecond line\n\nnew paragraph & more",
        tables=[Table(columns=[evil], rows=[[evil]], caption=evil)],
        figures=[Figure(fig, evil)],
    )
    out = write_html_report(tmp_path / "index.html", evil, [section], meta={evil: evil})
    text = out.read_text(encoding="utf-8")
    assert "<script" not in text
    assert text.count("&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;") >= 8  # title x2, toc, h2, p, th, td, caption, figure
    assert "<p>first &lt;script&gt;" in text and "<br>\nsecond line</p>" in text and "<p>new paragraph &amp; more</p>" in text


def test_figures_are_linked_relative_to_the_report_and_survive_a_copy(tmp_path: Path) -> None:
    folder = tmp_path / "report"
    a = png(folder / "pics" / "plan comparison.png", h=30, w=40)
    b = folder / "pics" / "clip.gif"
    iio.imwrite(b, np.zeros((2, 8, 6, 3), dtype=np.uint8), extension=".gif", duration=500, loop=0)
    sections = [Section("Pictures", figures=[Figure(a, "absolute path"), Figure(Path("pics/clip.gif"), "relative path")])]
    out = write_html_report(folder / "index.html", "r", sections)
    p = parse(out.read_text(encoding="utf-8"))
    assert p.attrs("img", "src") == ["pics/plan%20comparison.png", "pics/clip.gif"]
    assert p.attrs("img", "width") == ["40", "6"] and p.attrs("img", "height") == ["30", "8"]
    copy = shutil.copytree(folder, tmp_path / "elsewhere")
    for src in p.attrs("img", "src"):
        assert (copy / src.replace("%20", " ")).is_file()


def test_figures_outside_the_folder_are_refused_and_nothing_is_written(tmp_path: Path) -> None:
    outside = png(tmp_path / "outside.png")
    folder = tmp_path / "report"
    folder.mkdir()
    for fig in (Figure(outside, "abs"), Figure(Path("../outside.png"), "dotdot")):
        with pytest.raises(ValueError, match="outside the report folder"):
            write_html_report(folder / "index.html", "r", [Section("s", figures=[fig])])
    assert list(folder.iterdir()) == []


def test_missing_or_bad_figures_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"missing\.png"):
        write_html_report(tmp_path / "index.html", "r", [Section("s", figures=[Figure(Path("missing.png"), "c")])])
    (tmp_path / "fake.png").write_bytes(b"not a picture at all, no")
    with pytest.raises(ValueError, match=r"fake\.png: not a PNG"):
        write_html_report(tmp_path / "index.html", "r", [Section("s", figures=[Figure(Path("fake.png"), "c")])])
    with pytest.raises(ValueError, match=r"plot\.pdf"):
        Figure(Path("plot.pdf"), "c")
    assert not (tmp_path / "index.html").exists()


def test_table_formatting_and_highlighting() -> None:
    table = Table(
        columns=["planner", "PDMS", "collisions", "n"],
        rows=[["a", 0.8349, 2.0, 10], ["b", 0.8351, None, 10], ["c", None, 1.004, 12], ["d", float("nan"), 1.0, 9]],
        highlight={"PDMS": "higher", "collisions": "lower", "n": "higher"},
    )
    assert [table.format_cell(c) for c in table.rows[0]] == ["a", "0.83", "2.00", "10"]
    assert table.format_cell(None) == NOT_AVAILABLE == table.format_cell(float("nan"))
    assert table.format_cell(True) == "yes"
    assert Table(columns=["x"], rows=[[1 / 3]], digits=4).format_cell(1 / 3) == "0.3333"
    # compared as shown: 0.8349 -> 0.83 and 0.8351 -> 0.84; 1.004 and 1.0 both show 1.00 and tie
    assert table.best_rows("PDMS") == {1}
    assert table.best_rows("collisions") == {2, 3}
    assert table.best_rows("n") == {2}
    p = parse(render_html("t", [Section("s", tables=[table])], Path(".")))
    assert sorted(p.strong) == sorted(["0.84", "1.00", "1.00", "12"])
    assert p.cells.count(NOT_AVAILABLE) == 3


def test_bad_tables_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="row 1 has 1 cells for 2 columns"):
        Table(columns=["a", "b"], rows=[[1, 2], [3]], caption="t")
    with pytest.raises(ValueError, match="highlight column 'c'"):
        Table(columns=["a", "b"], rows=[], highlight={"c": "higher"})
    with pytest.raises(ValueError, match="direction of 'a'"):
        Table(columns=["a"], rows=[], highlight={"a": "best"})
    with pytest.raises(ValueError, match="holds a dict"):
        Table(columns=["a"], rows=[[{"x": 1}]])  # type: ignore[list-item]
    with pytest.raises(TypeError, match="section 's': tables must be Table objects"):
        render_html("t", [Section("s", tables=[["a", 1]])], Path("."))  # type: ignore[list-item]
    with pytest.raises(TypeError, match="must be Section objects"):
        render_html("t", ["intro"], Path("."))  # type: ignore[list-item]


def test_write_is_atomic_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    path = tmp_path / "index.html"
    write_html_report(path, "first", [Section("s")])
    write_html_report(path, "second", [Section("s")], meta={"seed": "7"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.html"]
    assert "<title>second</title>" in path.read_text(encoding="utf-8")
    with pytest.raises(ValueError, match=r"\.html"):
        write_html_report(tmp_path / "report.txt", "x", [])


def test_anchors_are_unique_and_the_toc_links_to_them(tmp_path: Path) -> None:
    sections = [
        Section("Results", subsections=[Section("Results"), Section("Planner: PDMS (%)")]),
        Section("Results"),
        Section("Contents"),
        Section("!!!"),
    ]
    p = parse(write_html_report(tmp_path / "index.html", "r", sections).read_text(encoding="utf-8"))
    ids = p.attrs("section", "id")
    assert ids == ["results", "results-2", "planner-pdms", "results-3", "contents-2", "section"]
    every_id = [a["id"] for _, a in p.tags if "id" in a]
    assert len(every_id) == len(set(every_id))
    toc = [h for h in p.attrs("a", "href") if h.startswith("#")]
    assert [h[1:] for h in toc[: len(ids)]] == ids


def test_rows_from_results() -> None:
    results = {
        "expert": {"pdms": 0.9, "risk": {"recall": 0.5}, "per_class": [0.1, 0.2], "name": "e", "ci": {"low": 0.8, "high": None}},
        "ego-mlp": {"pdms": 0.7, "collision": True, "ci": {"low": 0.6, "high": 0.75}},
    }
    columns = [
        Column("PDMS", "pdms", 100.0),
        Column("recall", "risk.recall", 100.0),
        Column("class 1", "per_class.1", 100.0),
        Column("collision", "collision"),
        Column("CI", "ci", 100.0, shown="interval"),
        Column("Δ", "pdms", 10.0, shown="signed"),
    ]
    assert rows_from_results(results, columns) == [
        ["expert", pytest.approx(90.0), 50.0, pytest.approx(20.0), None, "n/a", "+9.0"],
        ["ego-mlp", pytest.approx(70.0), None, None, True, "[60.0, 75.0]", "+7.0"],
    ]
    with pytest.raises(ValueError, match="results\\['expert'\\]: key 'risk' holds a dict"):
        rows_from_results(results, [Column("risk", "risk")])


def test_one_table_renders_as_markdown_text_and_html() -> None:
    results = {"a": {"pdms": 0.834, "n": 3}, "b|c": {"pdms": 0.912, "n": 4}}
    table = Table.of(results, [Column("PDMS", "pdms", 100.0, highlight="higher"), Column("n", "n")], "planner", "cap")
    assert table.to_markdown().splitlines() == ["| planner | PDMS | n |", "|---|---|---|", "| a | 83.4 | 3 |", "| b\\|c | **91.2** | 4 |"]
    assert table.to_text().splitlines()[2:] == ["a        83.4  3", "b|c      91.2  4"]
    p = parse(render_html("t", [Section("s", tables=[table])], Path(".")))
    assert p.strong == ["91.2"] and "83.4" in p.cells
    with pytest.raises(ValueError, match="highlight must be one of"):
        Column("CI", "ci", shown="interval", highlight="higher")
