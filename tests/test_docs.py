"""The documentation: every page is in the Sphinx toctree, and every relative link of the Markdown
pages (read as plain Markdown on GitHub, and by MyST in the Sphinx site) reaches an existing file
and heading.  The Sphinx build itself (``python -m sphinx -W``) runs in CI."""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
PAGES = sorted(DOCS.glob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def toctree_entries():
    text = (DOCS / "index.md").read_text()
    block = re.search(r"```\{toctree\}\n(.*?)```", text, re.S).group(1)
    return {line.strip() for line in block.splitlines() if line.strip() and not line.startswith(":")}


def github_slug(heading):
    """The anchor GitHub (and MyST's ``myst_heading_anchors``) gives a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # no headings inside code blocks
    return {github_slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", text, re.M)}


def test_every_page_is_in_the_toctree():
    pages = {page.stem for page in PAGES if page.stem != "index"}
    assert not pages - toctree_entries(), "add these pages to the toctree of docs/index.md"
    assert not toctree_entries() - pages, "the toctree of docs/index.md names missing pages"


def test_slug_rule():
    assert github_slug("The force Jacobian") == "the-force-jacobian"
    assert github_slug("HDF5 (schema version 2)") == "hdf5-schema-version-2"
    assert github_slug("Scenes: walls, gravity") == "scenes-walls-gravity"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_reach_files_and_headings(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target):
            continue  # web links are not checked (offline)
        path, _, anchor = target.partition("#")
        destination = (page.parent / path).resolve() if path else page
        assert destination.exists(), f"{page.name}: link to missing {target}"
        if anchor and destination.suffix == ".md":
            assert anchor in anchors(destination), f"{page.name}: no heading #{anchor} in {destination.name}"


def test_the_readme_command_line_block_runs_in_order_on_a_fresh_machine():
    """Each command of README's "Command line" block writes files no earlier command wrote (an existing
    output is refused without --overwrite), and reads only files an earlier command wrote: the parse
    of each command's output and input options, with the CLI's own argument parser."""
    import shlex

    from ase_bubbles.cli import build_parser

    readme = (DOCS.parent / "README.md").read_text()
    block = re.search(r"## Command line\n\n```bash\n(.*?)```", readme, re.S).group(1)
    commands = [shlex.split(line.split("#")[0]) for line in block.replace("\\\n", " ").splitlines()
                if line.strip().startswith("ase-bubbles")]
    parser = build_parser()
    written = set()
    for words in commands:
        if words[1] in ("--version", "--help"):
            continue
        args = parser.parse_args(words[1:])
        outputs = [getattr(args, name, None) for name in ("out", "traj", "plot")]
        if args.command == "export":
            outputs = [args.out or args.file.rsplit(".", 1)[0] + "." + args.format]
        if args.command in ("plot", "export", "view"):
            assert args.file in written, f"{' '.join(words)}: reads {args.file}, which no earlier command wrote"
        for path in filter(None, outputs):
            assert path not in written, f"{' '.join(words)}: {path} was written by an earlier command"
            written.add(path)


def _public_definitions():
    """Every public class and function of every module of the package, as (module, name, object)."""
    import importlib
    import inspect
    import pkgutil

    import ase_bubbles

    for info in pkgutil.walk_packages(ase_bubbles.__path__, "ase_bubbles."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if not name.startswith("_") and (inspect.isfunction(obj) or inspect.isclass(obj)) \
                    and getattr(obj, "__module__", None) == info.name:
                yield info.name, name, obj


def test_every_public_name_has_an_api_page():
    """The API reference (docs/api.md: autosummary, recursive, one page per module) documents a class or
    function of a module only if it has a docstring (autodoc leaves undocumented members out); the
    package's re-exports (``ase_bubbles.__all__``, e.g. the function ``sweep`` beside the module
    ``ase_bubbles.protocol.sweep``) are named in the package docstring with a reference to the module
    that defines them, so ``SweepResult``, ``SweepError`` and ``sweep_lengths`` are reached from there."""
    import ase_bubbles

    undocumented = [f"{module}.{name}" for module, name, obj in _public_definitions() if not (obj.__doc__ or "").strip()]
    assert not undocumented, "give these a docstring (or a leading underscore): " + ", ".join(undocumented)
    for name in ase_bubbles.__all__:
        if name == "__version__":
            continue
        obj = getattr(ase_bubbles, name)
        assert f"`~{obj.__module__}.{name}`" in ase_bubbles.__doc__, name
    for name in ("SweepResult", "SweepError", "sweep_lengths"):
        assert f"ase_bubbles.protocol.sweep.{name}`" in ase_bubbles.__doc__
