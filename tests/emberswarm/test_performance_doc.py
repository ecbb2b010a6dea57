"""docs/PERFORMANCE.md and README.md's performance table are what docs/performance.py makes from the
committed bench JSONs (an edited JSON or a hand-edited doc fails here); every registry entry resolves; the README
stays one screen (words, rows, row length, no commit hashes outside links to JSON); the documents' links and
anchors resolve.  Each check is also run on a mutated copy, to show that it can fail."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# the generator is a tool of the repository (it reads docs/results/), not a module of the package
_spec = importlib.util.spec_from_file_location("performance_doc", ROOT / "docs" / "performance.py")
pd = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pd)
DOCS = ("README.md", "docs/PERFORMANCE.md", "docs/RESULTS.md", "docs/CLI.md", "docs/MODELLING.md", "docs/COMMS.md")
HASH = re.compile(r"(?<![\w/.-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![\w/-])")
JSON_LINK = re.compile(r"\]\([^)\s]*\.json\)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")


def words(text: str) -> int:
    """What `wc -w` counts."""
    return len(text.split())


def table_rows(readme: str) -> list[str]:
    """The data rows of the README's generated performance table."""
    block = readme[readme.index(pd.BEGIN):readme.index(pd.END)]
    return [line for line in block.splitlines()[3:] if line.startswith("|")]


def hashes_outside_json_links(text: str) -> list[str]:
    """Commit-hash-like tokens (7 to 40 hex digits, with a letter and a digit) not inside a link to a .json."""
    return HASH.findall(JSON_LINK.sub("](JSON)", text))


def anchors(md: Path) -> set[str]:
    """The anchors a Markdown file defines: GitHub's slug of each heading and each explicit {#id}."""
    out = set()
    for line in md.read_text().splitlines():
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
            explicit = re.search(r"\{#([\w-]+)\}\s*$", heading)
            if explicit:
                out.add(explicit.group(1))
                heading = heading[:explicit.start()].strip()
            out.add(pd.slug(heading))
    return out


def broken_links(md: Path, root: Path) -> list[str]:
    """Relative links of ``md`` whose file, or whose anchor in a Markdown file, does not exist."""
    bad = []
    text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
    for m in LINK.finditer(text):
        target = m.group(1) or m.group(2)
        if re.match(r"^[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (md.parent / path).resolve() if path else md.resolve()
        if not dest.exists() or not dest.is_relative_to(root.resolve()):
            bad.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(target)
    return bad


def _copy(tmp: Path) -> Path:
    """The registry, the two generated files and every folder of JSONs the registry reads, under ``tmp``."""
    reg = pd.load(ROOT)
    for rel in ("README.md", "docs/PERFORMANCE.md", "docs/performance.toml"):
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp / rel)
    for folder in {Path(m["json"]).parent for r in reg["row"] for m in r["measurement"] if "json" in m}:
        shutil.copytree(ROOT / folder, tmp / folder, dirs_exist_ok=True,
                        ignore=lambda _d, names: [n for n in names if not n.endswith(".json")])
    return tmp


def test_the_documents_are_what_the_generator_makes():
    for rel, text in pd.generate(ROOT).items():
        assert (ROOT / rel).read_text() == text, f"{rel} is stale: run `make docs`"
    assert pd.main(["--check"]) == 0


def test_check_fails_on_an_edited_json_or_a_hand_edited_doc(tmp_path, capsys):
    root = _copy(tmp_path)
    assert pd.main(["--check", "--root", str(root)]) == 0
    bench = root / "docs/results/bench_world/bench_world_600.json"  # the README's first row reads it
    data = json.loads(bench.read_text())
    data["ms_per_tick_median"] = 9.99
    bench.write_text(json.dumps(data))
    capsys.readouterr()
    assert pd.main(["--check", "--root", str(root)]) == 1
    err = capsys.readouterr().err
    assert "docs/PERFORMANCE.md" in err and "README.md is not" in err
    assert pd.main(["--root", str(root)]) == 0  # regenerate: now current again
    row = next(line for line in (root / "README.md").read_text().splitlines() if "9.99 ms" in line)
    assert "≤ 1.0 ms: **missed**" in row  # the verdict is the check's, read from the same JSON
    assert pd.main(["--check", "--root", str(root)]) == 0
    doc = root / "docs/PERFORMANCE.md"
    doc.write_text(doc.read_text().replace("9.99 ms", "0.50 ms", 1))
    capsys.readouterr()
    assert pd.main(["--check", "--root", str(root)]) == 1
    err = capsys.readouterr().err
    assert "docs/PERFORMANCE.md" in err and "README.md is not" not in err


def test_every_registry_entry_resolves_and_reads_its_figure_from_its_json(tmp_path):
    reg, cache = pd.load(ROOT), {}
    assert reg["row"]
    for row in reg["row"]:
        assert row["name"] and row["command"] and row["measurement"], row.get("name")
        for m in row["measurement"]:
            if "json" not in m:
                assert m["text"] and m["source"], (row["name"], m)  # a figure with no JSON says where it is from
                continue
            assert (ROOT / m["json"]).is_file(), m["json"]
            values = pd._values(m, ROOT, cache)
            assert values and all(v is not None for v in values.values()), (row["name"], m["json"])
            assert pd.figure(m, ROOT, cache) and "{" not in pd.figure(m, ROOT, cache)
            pd.detail(m, ROOT, cache)
    # a field that does not exist fails, naming it
    with pytest.raises(KeyError, match="no_such_field"):
        pd.resolve("no_such_field", ROOT / "docs/results/bench_world/bench_world_600.json", {})
    assert pd.resolve("max(by_burning.*.ticks)", ROOT / "docs/results/bench_world/bench_world_600.json", {}) == 229


def test_a_verdict_is_computed_from_its_check():
    m = {"json": "docs/results/bench_world/bench_world_600.json", "values": {"median": "ms_per_tick_median"}}
    median = pd._values(m, ROOT, {})["median"]
    assert pd.verdict({**m, "check": f"median <= {median + 0.01:.3f}"}, ROOT, {}) == "met"
    assert pd.verdict({**m, "check": f"median < {median - 0.01:.3f}", "verdict_note": ", once"}, ROOT, {}) == \
        "**missed**, once"
    assert pd.verdict({**m, "check": "median >= 0 and median > 1000000"}, ROOT, {}) == "**missed**"  # both must hold
    with pytest.raises(ValueError, match="is not NAME"):
        pd.verdict({**m, "check": "median == 1"}, ROOT, {})
    assert pd.verdict({**m, "verdict": "borderline"}, ROOT, {}) == "borderline"  # no check: its text


def test_the_readme_stays_one_screen():
    readme = (ROOT / "README.md").read_text()
    assert readme.startswith("# EmberSwarm")
    head = readme[:readme.index("## What is here")]
    assert "make run " in head and "make test " in head  # the two set-up commands come first (.ci/run calls it)
    assert words(readme) <= 1500
    rows = table_rows(readme)
    assert 0 < len(rows) <= 15
    assert max(map(len, rows)) <= 200
    assert hashes_outside_json_links(readme) == []
    assert len(rows) == sum(1 for r in pd.load(ROOT)["row"] if r.get("readme"))


def test_the_readme_checks_fail_on_a_mutated_readme():
    readme = (ROOT / "README.md").read_text()
    assert words(readme + " word" * 1500) > 1500
    row = table_rows(readme)[0]
    longer = readme.replace(row, row + "x" * 200, 1)
    assert max(map(len, table_rows(longer))) > 200
    more = readme.replace(pd.END, "\n".join([row] * 15) + "\n" + pd.END)
    assert len(table_rows(more)) > 15
    assert hashes_outside_json_links(readme + "\nmeasured at `a098278`.\n") == ["a098278"]
    assert hashes_outside_json_links("[JSON](docs/results/x/bench_a098278.json) 1000 bf16 fp32 deadbeef") == []
    assert hashes_outside_json_links("(docs/results/x/bench_a098278.txt) and 4d6709c190ed") == ["4d6709c190ed"]


@pytest.mark.parametrize("rel", DOCS)
def test_the_documents_links_and_anchors_resolve(rel):
    assert broken_links(ROOT / rel, ROOT) == []


def test_the_link_check_fails_on_a_broken_link_or_anchor(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "A.md").write_text("# A\n\n## The heading, here {#short}\n")
    md = tmp_path / "README.md"
    md.write_text("[ok](docs/A.md#short) [ok](docs/A.md#the-heading-here) [x](docs/B.md) [y](docs/A.md#nope)\n"
                  "[z](#missing) [web](https://example.org)\n")
    assert broken_links(md, tmp_path) == ["docs/B.md", "docs/A.md#nope", "#missing"]
