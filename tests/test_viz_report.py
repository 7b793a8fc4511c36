"""Tests of adr1.viz.report: escaping, figure paths, table formatting, anchors, atomic writing."""

from __future__ import annotations

import base64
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


def test_figures_are_embedded_so_the_page_alone_survives_a_copy(tmp_path: Path) -> None:
    folder = tmp_path / "report"
    a = png(folder / "pics" / "plan comparison.png", h=30, w=40)
    b = folder / "pics" / "clip.gif"
    iio.imwrite(b, np.zeros((2, 8, 6, 3), dtype=np.uint8), extension=".gif", duration=500, loop=0)
    outside = png(tmp_path / "outside.png")
    figures = [Figure(a, "absolute path"), Figure(Path("pics/clip.gif"), "relative path"), Figure(Path("../outside.png"), "outside")]
    out = write_html_report(folder / "index.html", "r", [Section("Pictures", figures=figures)])
    copy = tmp_path / "elsewhere" / "index.html"
    copy.parent.mkdir()
    shutil.copy(out, copy)
    text = copy.read_text(encoding="utf-8")
    p = parse(text)
    sources = p.attrs("img", "src")
    assert [s.split(",", 1)[0] for s in sources] == ["data:image/png;base64", "data:image/gif;base64", "data:image/png;base64"]
    assert [base64.b64decode(s.split(",", 1)[1]) for s in sources] == [a.read_bytes(), b.read_bytes(), outside.read_bytes()]
    assert p.attrs("img", "width") == ["40", "6", "20"] and p.attrs("img", "height") == ["30", "8", "12"]
    assert not [h for h in p.attrs("a", "href") if not h.startswith("#")]  # no link to a local file
    # a figure inside the folder names its file there (as text)
    assert "(pics/plan comparison.png)" in text and "(pics/clip.gif)" in text and "outside.png" not in text


def test_warnings_are_boxed_above_the_contents_and_escaped(tmp_path: Path) -> None:
    out = write_html_report(tmp_path / "index.html", "r", [Section("s")], warnings=["iwm < copy-last", "<b>critic</b>"])
    text = out.read_text(encoding="utf-8")
    box = text[text.index('<div class="warnings"') : text.index('<nav class="toc"')]
    assert "Warnings (2)" in box and "<li>iwm &lt; copy-last</li>" in box and "&lt;b&gt;critic&lt;/b&gt;" in box
    assert 'class="warnings"' not in write_html_report(tmp_path / "index.html", "r", [Section("s")]).read_text(encoding="utf-8")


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


# --------------------------------------------------------------------------- the demo report's warnings and pictures


def _rfb_row(f_iou: float, g_iou: float = 20.0, false_alarm: float | None = 5.0) -> dict:
    return {"g_iou": g_iou, "f_iou": f_iou, "daf": 5.0, "surface": 40.0, "risk": {"false_alarm": false_alarm}}


def _results(**overrides) -> dict:
    """A hand-made results.json: every learned row above its references, every critic discriminating."""

    def interval(value: float, low: float, high: float) -> dict:
        return {"value": value, "low": low, "high": high}

    results = {
        "rfb": {
            "copy-last": _rfb_row(10.0),
            "warp-last": _rfb_row(11.0),
            "constant-velocity": _rfb_row(12.0),
            "oracle": _rfb_row(100.0, 100.0),
            "optimistic": _rfb_row(13.0),
            "iwm": _rfb_row(14.0),
        },
        "rfb_comparisons": [{"a": "iwm", "b": "copy-last", "groups": {"failure": {"f_iou": interval(4.0, 1.0, 7.0)}}}],
        "pdm": {
            "constant-velocity": {"pdms": 0.50},
            "expert": {"pdms": 0.95},
            "diffusion-drive": {"pdms": 0.70},
            "diffusion-drive+oracle": {"pdms": 0.80},
            "diffusion-drive+null": {"pdms": 0.69},
            "diffusion-drive+iwm": {"pdms": 0.75},
            "diffusion-drive+null-short": {"pdms": 0.70},
        },
        "pdm_comparisons": [
            {"a": "diffusion-drive+iwm", "b": "diffusion-drive", "difference": {"pdms": interval(0.05, 0.01, 0.09)}},
        ],
        "refinements": {
            "diffusion-drive+iwm": {
                "steps": 30,
                "alignment": {"collision_false_alarms": 0.2, "offroad_false_alarms": 0.1},
                "collision_share": {"min": 0.1, "max": 0.6},
            },
        },
    }
    for path, value in overrides.items():
        *keys, last = path.split("__")
        target = results
        for key in keys:
            target = target[key]
        target[last] = value
    return results


def test_no_warning_when_every_learned_row_beats_its_references() -> None:
    from adr1.demo.warning_rules import result_warnings

    assert result_warnings(_results()) == []


def test_a_learned_world_model_below_copy_last_is_warned_with_its_paired_interval() -> None:
    from adr1.demo.warning_rules import result_warnings

    results = _results(rfb__iwm=_rfb_row(8.0, g_iou=20.0))
    results["rfb_comparisons"][0]["groups"]["failure"]["f_iou"] = {"value": -2.0, "low": -3.0, "high": 1.0}
    found = result_warnings(results)
    assert [(w["rule"], w["row"]) for w in found] == [("below-reference", "iwm"), ("below-reference", "iwm")]
    assert "copy-last" in found[0]["message"] and "f-IoU 8.0 < 10.0" in found[0]["message"]
    assert "paired difference -2.0 [-3.0, +1.0]: within noise" in found[0]["message"]
    assert "warp-last" in found[1]["message"] and "f-IoU 8.0 < 11.0" in found[1]["message"]
    # constant velocity and the oracle are references too, not learned rows; a learned row below them alone is no finding
    assert result_warnings(_results(rfb__optimistic=_rfb_row(11.5))) == []


def test_false_alarms_of_half_or_more_are_warned_for_world_models_and_critics() -> None:
    from adr1.demo.warning_rules import result_warnings

    found = result_warnings(_results(rfb__iwm=_rfb_row(14.0, false_alarm=94.0), rfb__oracle=_rfb_row(100.0, 100.0, false_alarm=90.0)))
    assert [(w["rule"], w["row"]) for w in found] == [("false-alarms", "iwm")]
    assert "94 % of the safe clips" in found[0]["message"]
    assert result_warnings(_results(rfb__iwm=_rfb_row(14.0, false_alarm=49.9))) == []
    alarms = {"collision_false_alarms": 1.0, "offroad_false_alarms": 0.5}
    found = result_warnings(_results(**{"refinements__diffusion-drive+iwm__alignment": alarms}))
    assert [(w["rule"], w["row"]) for w in found] == [("false-alarms", "diffusion-drive+iwm")] * 2
    assert "100 % of the collision-free candidates colliding" in found[0]["message"]
    assert "50 % of the on-road candidates off-road" in found[1]["message"]


def test_a_critic_whose_collision_share_never_moves_off_0_or_1_is_degenerate() -> None:
    from adr1.demo.warning_rules import result_warnings

    collided = {"collision_recall": 0.0, "collisions": 12}
    for share, words in (({"min": 1.0, "max": 1.0}, "every candidate"), ({"min": 0.0, "max": 0.01}, "12 of its candidates collided")):
        run = {"refinements__diffusion-drive+iwm__collision_share": share, "refinements__diffusion-drive+iwm__alignment": collided}
        found = result_warnings(_results(**run))
        assert [(w["rule"], w["row"]) for w in found] == [("degenerate-critic", "diffusion-drive+iwm")]
        assert words in found[0]["message"] and "30 steps" in found[0]["message"]
    assert result_warnings(_results(**{"refinements__diffusion-drive+iwm__collision_share": {"min": 0.0, "max": 1.0}})) == []
    # a critic that sees no collision where no candidate collided (the oracle on a safe set) is right, not degenerate
    safe = {"collision_recall": None, "collisions": 0}
    run = {
        "refinements__diffusion-drive+iwm__collision_share": {"min": 0.0, "max": 0.0},
        "refinements__diffusion-drive+iwm__alignment": safe,
    }
    assert result_warnings(_results(**run)) == []


def test_learned_planners_below_constant_velocity_their_il_start_or_their_null_control_are_warned() -> None:
    from adr1.demo.warning_rules import result_warnings

    found = result_warnings(_results(**{"pdm__diffusion-drive+iwm": {"pdms": 0.40}}))
    assert [w["row"] for w in found] == ["diffusion-drive+iwm"] * 3
    messages = [w["message"] for w in found]
    assert "below constant-velocity (a trivial reference) at 50.0" in messages[0]
    assert "below diffusion-drive (its IL start) at 70.0; paired difference +5.0 [+1.0, +9.0]" in messages[1]
    # the learned critic's null control is the one of its (short) budget
    assert "below diffusion-drive+null-short (its null control)" in messages[2]
    # a null control below its IL start is no finding (it is not meant to beat it); the IL planner below constant velocity is
    found = result_warnings(_results(**{"pdm__diffusion-drive+null": {"pdms": 0.60}, "pdm__diffusion-drive": {"pdms": 0.45}}))
    assert [w["row"] for w in found] == ["diffusion-drive"]


def test_log_panels_span_the_data_not_five_empty_decades() -> None:
    from adr1.train.curves import log_axis

    assert log_axis([1.5, 7.0]) == (pytest.approx(7e-3), 1.5)  # the axis starts at the smallest value
    assert log_axis([1e-6, 0.0, 2.0]) == (pytest.approx(2e-3), pytest.approx(2e-3))  # a fidelity of 1e-6 sits on the floor
    assert log_axis([0.0]) == (1e-6, 1e-6) and log_axis([]) == (1e-6, 1e-6)


def test_imagination_gifs_show_the_shared_history_in_every_panel(tmp_path: Path) -> None:
    from adr1.occupancy.classes import CLASS_ID, FREE
    from adr1.occupancy.grid import TINY
    from adr1.viz import FrameSequence, side_by_side_gif

    frames, history = 5, 3
    semantics = np.full((frames, *TINY.shape), FREE, dtype=np.uint8)
    semantics[:, :, : TINY.shape[1] // 2, 0] = CLASS_ID["driveable_surface"]
    truth = FrameSequence(semantics=semantics, grid=TINY, history=history, name="truth")
    imagined = FrameSequence(semantics=semantics[history:].copy(), grid=TINY, start=history, history=history, name="imagined")
    imagined.semantics[:, :, :, 0] = CLASS_ID["vegetation"]
    gif = iio.imread(side_by_side_gif([truth, imagined], ["true future", "model imagines"], tmp_path / "pair.gif"), index=None)
    assert gif.shape[0] == frames
    width, below_title = gif.shape[2] // 2, gif.shape[1] // 5
    for k in range(frames):
        left, right = gif[k, below_title:, :width], gif[k, below_title:, width:]
        # a history frame (up to t) is the same picture in both panels; a future frame is each sequence's own
        assert np.array_equal(left, right) == (k < history), k
