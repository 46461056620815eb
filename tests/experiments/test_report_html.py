"""The report's HTML page, parsed with html.parser: the inline Markdown its blocks carry is rendered, not shown as
written."""

from __future__ import annotations

from html.parser import HTMLParser

from sourceseek.experiments.report import Report


class _Page(HTMLParser):
    """The page's text outside any tag, and the text of each <code> and <strong> element."""

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.text: list[str] = []
        self.elements: dict[str, list[str]] = {"code": [], "strong": []}

    def handle_starttag(self, tag, attrs):
        if tag in ("meta", "img", "br"):  # void elements: no end tag
            return
        self.stack.append(tag)
        if tag in self.elements:
            self.elements[tag].append("")

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, (self.stack, tag)
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)
        for tag in self.elements:
            if tag in self.stack:
                self.elements[tag][-1] += data


def _parse(page: str) -> _Page:
    p = _Page()
    p.feed(page)
    p.close()
    return p


def test_code_spans_and_bold_are_rendered_in_paragraphs_and_embedded_markdown(tmp_path):
    rep = Report("t")
    rep.paragraph("Camera models (the `--degrade` text): harsh; see `sourceseek sweep-report sweeps/NAME`.")
    rep.markdown("# Targets\n\nRouted by `condition_routing_bound`, **fast** or not.\n\n"
                 "- the `rule` in a bullet\n\n"
                 "| target | pass |\n|---|---|\n| hybrid <= single | **no** |\n| `x < y` & co | yes |\n")
    page = _parse(rep.to_html(tmp_path))
    text = "".join(page.text)
    assert "`" not in text and "**" not in text, text
    assert page.elements["code"] == ["--degrade", "sourceseek sweep-report sweeps/NAME", "condition_routing_bound",
                                     "rule", "x < y"]
    assert page.elements["strong"] == ["fast", "no"]
    assert "hybrid <= single" in text and "& co" in text  # the rest still escaped and shown as written
    # the Markdown file keeps the markup
    assert "`--degrade`" in rep.to_markdown() and "**no**" in rep.to_markdown()


def test_text_without_markup_and_lone_stars_are_unchanged(tmp_path):
    rep = Report("t").paragraph("V_q > chi * V_{3-q} and 2 * 3 = 6; a lone ` tick")
    page = _parse(rep.to_html(tmp_path))
    assert "V_q > chi * V_{3-q} and 2 * 3 = 6; a lone ` tick" in "".join(page.text)
    assert page.elements == {"code": [], "strong": []}


class _Parents(HTMLParser):
    """The open elements (tag, class) around each <table>."""

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[tuple[str, str]] = []
        self.tables: list[list[tuple[str, str]]] = []

    def handle_starttag(self, tag, attrs):
        if tag in ("meta", "img", "br"):
            return
        if tag == "table":
            self.tables.append(list(self.stack))
        self.stack.append((tag, dict(attrs).get("class") or ""))

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1][0] == tag, (self.stack, tag)
        self.stack.pop()


def test_every_table_scrolls_in_a_box_of_its_own_not_the_page(tmp_path):
    wide = ["model", *[f"regime {i}" for i in range(25)]]
    rep = Report("t").table(wide, [["yolo", *[0.1] * 25]], caption="c")
    rep.markdown("| a | b |\n|---|---|\n| 1 | 2 |\n")
    page = rep.to_html(tmp_path)
    p = _Parents()
    p.feed(page)
    assert len(p.tables) == 2
    assert all(around[-1] == ("div", "wide") for around in p.tables), p.tables
    assert ".wide{overflow-x:auto}" in page


def test_a_percent_sign_stays_on_the_line_of_its_figure_in_table_cells(tmp_path):
    rep = Report("t").table(["reached", "reach 95 % CI"], [["1 (25.00 %)", "[0.63, 80.59] %"]])
    rep.markdown("| gated | note |\n|---|---|\n| 2.50 % | 5 % of the frames |\n")
    page = _parse(rep.to_html(tmp_path))
    cells = [t for t in page.text if "%" in t and t.strip()]
    assert {"1 (25.00\xa0%)", "[0.63, 80.59]\xa0%", "2.50\xa0%", "5\xa0% of the frames"} <= set(cells), cells
    assert "reach 95 % CI" in cells  # headers wrap as before
