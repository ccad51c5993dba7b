"""The docs stand alone: every link and repository path they name exists in the checkout, and
no file in the repository points outside it.

Rules (what counts as what):

* Markdown files: every ``*.md`` the repository holds (tracked, or new and not git-ignored),
  outside ``.venv``, ``.git`` and other git-ignored trees (``kernel_test/.vng``).
* A link is an inline ``[text](target)`` / ``![alt](target)`` or a reference definition
  ``[label]: target`` outside code. Targets with a URL scheme are not checked. A relative target
  must exist, relative to the Markdown file; ``<file>.md#anchor`` (or ``#anchor`` alone) needs
  a heading with that GitHub slug in that file.
* A repository path is a whitespace-separated token of an inline code span (not a fenced
  block) that contains ``/``, does not start with ``/``, ``~``, ``-`` or a URL scheme, and
  either starts with a top-level entry of the repository (``boards/``, ``firmware/``, ...) or
  ends in one of ``PATH_SUFFIXES``. It must exist, relative to the repository root or to the
  Markdown file. A token with a ``<placeholder>`` or ``$VAR`` is a pattern, not a path, and is
  skipped; one with ``*`` or ``?`` is a glob and must match at least one file. Paths on a board
  or in a run directory (``/dev/...``, ``/var/lib/...``, ``/opt/pod/...``) are absolute, and
  ``runs/<UTC time>-<scenario>``, ``<out>.partial`` have placeholders: none is a repository
  path. A path git ignores (``kernel_test/.vng``, ``runs/...``) is generated, not a repository
  file, and is skipped.
* Outside the repository: in any text file, a ``../`` path that leaves the repository from that
  file's directory (or names nothing there), the absolute path of the directory the checkout
  sits in (unless that is ``/`` or a top-level system directory like ``/tmp``), and a named
  Markdown file (a name ending in ``.md``) that is not in the repository.
"""

from __future__ import annotations

import glob
import os
import re
import subprocess
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: trees that are never the repository's own files (the fallback when git is not there)
SKIP_DIRS = {".git", ".venv", ".vng", "__pycache__", ".pytest_cache", ".ruff_cache",
             ".hypothesis", ".lock-venv", "node_modules", "build", "runs", "bench-results"}
#: a code-span token with a '/' and one of these endings is a repository path
PATH_SUFFIXES = (".md", ".toml", ".py", ".yaml", ".yml", ".dbc", ".sh", ".service",
                 ".rules", ".cfg", ".ini", ".lock")


# ----------------------------------------------------------------------------- the files
def _git(*args: str, stdin: str | None = None, ok: tuple[int, ...] = (0,)) -> str | None:
    """git's output, or None without git (not installed, not a checkout)."""
    try:
        r = subprocess.run(["git", *args], cwd=REPO, input=stdin, capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode in ok else None


@cache
def repo_files() -> tuple[Path, ...]:
    """Tracked files plus new ones that are not git-ignored; without git, a walk."""
    out = _git("ls-files", "-z", "--cached", "--others", "--exclude-standard")
    if out is not None:
        names = [n for n in out.split("\0") if n]
    else:
        names = []
        for root, dirs, files in os.walk(REPO):
            dirs[:] = [d for d in dirs if d not in SKIP_DIRS and not d.endswith(".egg-info")]
            names += [str(Path(root, f).relative_to(REPO)) for f in files]
    paths = []
    for n in sorted(set(names)):
        p = REPO / n
        if p.is_file() and not SKIP_DIRS.intersection(Path(n).parts):
            paths.append(p)
    return tuple(paths)


@cache
def text_of(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def text_files() -> list[Path]:
    return [p for p in repo_files() if text_of(p) is not None]


def markdown_files() -> list[Path]:
    return [p for p in repo_files() if p.suffix == ".md"]


@cache
def top_level_entries() -> frozenset[str]:
    return frozenset(p.relative_to(REPO).parts[0] for p in repo_files())


def ignored(rel_paths: list[str]) -> set[str]:
    """Which of these repository-relative paths git ignores (generated trees)."""
    if not rel_paths:
        return set()
    # each path also as a directory: a pattern like ``.vng/`` matches a directory only, and
    # in a fresh clone the generated directory does not exist yet for git to see
    asked = [q for r in rel_paths for q in (r, r.rstrip("/") + "/")]
    # exit status 1: none of them is ignored
    out = _git("check-ignore", "--no-index", "--stdin", stdin="\n".join(asked) + "\n",
               ok=(0, 1))
    if out is not None:
        return {line.rstrip("/") for line in out.splitlines()}
    # without git: a path with a component in the skip list counts as ignored
    return {r for r in rel_paths if SKIP_DIRS.intersection(Path(r).parts)}


def rel(path: Path) -> str:
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


# ------------------------------------------------------------------------ Markdown parsing
_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")


def strip_fences(text: str) -> str:
    """The text with fenced code blocks blanked (line count kept)."""
    out, fence = [], None
    for line in text.split("\n"):
        m = _FENCE.match(line)
        if fence is None and m:
            fence = m.group(1)[0] * len(m.group(1))
            out.append("")
        elif fence is not None:
            if line.strip().startswith(fence) and set(line.strip()) <= {fence[0]}:
                fence = None
            out.append("")
        else:
            out.append(line)
    return "\n".join(out)


def code_spans(text: str) -> tuple[list[tuple[int, str]], str]:
    """Inline code spans (line number, content) of fence-free text, and the text with them
    blanked. A run of N backticks opens a span that the next run of exactly N closes."""
    spans: list[tuple[int, str]] = []
    rest: list[str] = []
    i = 0
    runs = list(re.finditer(r"`+", text))
    k = 0
    while k < len(runs):
        opener = runs[k]
        closer = next((r for r in runs[k + 1:] if len(r.group()) == len(opener.group())), None)
        if closer is None:
            k += 1
            continue
        rest.append(text[i:opener.start()])
        body = text[opener.end():closer.start()]
        spans.append((text.count("\n", 0, opener.start()) + 1, body.replace("\n", " ")))
        rest.append(re.sub(r"[^\n]", " ", text[opener.start():closer.end()]))
        i = closer.end()
        k = runs.index(closer) + 1
    rest.append(text[i:])
    return spans, "".join(rest)


_INLINE_LINK = re.compile(
    r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*(<[^>]*>|[^)\s]+)(?:\s+[\"'(][^)]*)?\)")
_REF_DEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)", re.M)
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$", re.M)
_HTML_ANCHOR = re.compile(r"<a\s[^>]*(?:name|id)=\"([^\"]+)\"", re.I)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def links(path: Path) -> list[tuple[int, str]]:
    _, prose = code_spans(strip_fences(text_of(path) or ""))
    found = []
    for rx in (_INLINE_LINK, _REF_DEF):
        for m in rx.finditer(prose):
            target = m.group(1).strip("<>")
            found.append((prose.count("\n", 0, m.start()) + 1, target))
    return found


def github_slug(heading: str) -> str:
    """GitHub's anchor for a heading: the rendered text lower-cased, punctuation other than
    '-' and '_' dropped, each space a '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links -> their text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "")
    text = text.strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in "-_ ")
    return text.replace(" ", "-")


@cache
def anchors(path: Path) -> frozenset[str]:
    text = strip_fences(text_of(path) or "")
    seen: dict[str, int] = {}
    out = set(_HTML_ANCHOR.findall(text))
    for m in _HEADING.finditer(text):
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return frozenset(out)


# --------------------------------------------------------------------- repository paths
_PLACEHOLDER = re.compile(r"[<>{}$]|\.\.\.|…")


def path_candidates(path: Path) -> list[tuple[int, str]]:
    """Code-span tokens of a Markdown file that name a repository path (module docstring)."""
    spans, _ = code_spans(strip_fences(text_of(path) or ""))
    top = top_level_entries()
    found = []
    for line, body in spans:
        for tok in body.split():
            tok = tok.strip("'\"(),;[]")
            tok = tok.split("::")[0]                 # pytest node ids
            tok = re.sub(r":\d+(?::\d+)?$", "", tok)  # file:line
            tok = tok.rstrip(":.")
            if "/" not in tok or tok.startswith(("/", "~", "-")) or _SCHEME.match(tok):
                continue
            if _PLACEHOLDER.search(tok) or "=" in tok:
                continue
            if Path(tok).parts[0] in top or tok.rstrip("/").endswith(PATH_SUFFIXES):
                found.append((line, tok))
    return found


def exists_in_repo(token: str, base: Path) -> bool:
    for root in (REPO, base):
        target = (root / token).resolve()
        if not target.is_relative_to(REPO):
            continue
        if any(c in token for c in "*?"):
            if glob.glob(str(root / token)):
                return True
        elif target.exists():
            return True
    return False


# ----------------------------------------------------------------------------- the tests
def test_there_is_documentation() -> None:
    names = {rel(p) for p in markdown_files()}
    assert {"README.md", "deploy/README.md", "docs/design.md", "docs/run_directory.md",
            "docs/scenarios.md"} <= names, sorted(names)
    assert not any(".venv" in n or ".vng" in n for n in names)


@pytest.mark.parametrize("md", markdown_files(), ids=rel)
def test_markdown_links_resolve(md: Path) -> None:
    bad = []
    for line, target in links(md):
        if _SCHEME.match(target):
            continue
        file_part, _, anchor = target.partition("#")
        dest = (md.parent / file_part).resolve() if file_part else md
        where = f"{rel(md)}:{line}: ({target})"
        if not dest.is_relative_to(REPO):
            bad.append(f"{where} leaves the repository")
        elif not dest.exists():
            bad.append(f"{where} does not exist")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{where} has no heading #{anchor} in {rel(dest)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("md", markdown_files(), ids=rel)
def test_markdown_repository_paths_exist(md: Path) -> None:
    cands = path_candidates(md)
    generated = ignored([tok.rstrip("/") for _, tok in cands])
    bad = [f"{rel(md)}:{line}: `{tok}`" for line, tok in cands
           if tok.rstrip("/") not in generated and not exists_in_repo(tok, md.parent)]
    assert not bad, "repository paths that do not exist:\n" + "\n".join(bad)


_DOTDOT = re.compile(r"(?<![\w.])((?:\.\./)+[\w.\-/]*)")
_MD_NAME = re.compile(r"(?<![\w./$<>{}*-])([\w./-]*[\w-]\.md)(?![\w-])")


def outside_references(path: Path) -> list[str]:
    """``../`` escapes and mentions of the directory the checkout sits in (module
    docstring)."""
    text = text_of(path) or ""
    bad = []
    for m in _DOTDOT.finditer(text):
        target = (path.parent / m.group(1)).resolve()
        if not target.is_relative_to(REPO) or not target.exists():
            bad.append(f"{rel(path)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(1)}")
    loc = workspace_prefix()
    if loc is not None and loc in text:
        bad.append(f"{rel(path)}:{text.count(chr(10), 0, text.index(loc)) + 1}: names {loc}")
    return bad


#: top-level directories of a Linux file system: the docs name real paths under them
#: (``/tmp/...``, ``/opt/pod/...``), so a checkout directly inside one says nothing
FHS_TOP = frozenset({"bin", "boot", "dev", "etc", "home", "lib", "media", "mnt", "opt", "proc",
                     "root", "run", "sbin", "srv", "sys", "tmp", "usr", "var"})


def workspace_prefix() -> str | None:
    """The directory the checkout sits in, as a path prefix (the checkout's parent and a
    separator): a file that names it points beside the repository. None when that directory
    is the root or a top-level system directory."""
    parent = REPO.parent
    if parent == Path(parent.anchor) or (len(parent.parts) == 2 and parent.name in FHS_TOP):
        return None
    return str(parent) + os.sep


def missing_markdown_names(path: Path) -> list[str]:
    """Markdown files that ``path`` names and the repository does not hold."""
    text = text_of(path) or ""
    md_names = {p.name for p in markdown_files()}
    bad = []
    for m in _MD_NAME.finditer(text):
        tok = m.group(1).rstrip(".")
        if tok.startswith("/"):  # absolute: a path on a board (/opt/pod/...), not the repo's
            continue
        ok = exists_in_repo(tok, path.parent) if "/" in tok else tok in md_names
        if not ok:
            bad.append(f"{rel(path)}:{text.count(chr(10), 0, m.start()) + 1}: {tok}")
    return bad


def test_nothing_points_outside_the_repository() -> None:
    bad = [b for p in text_files() for b in outside_references(p)]
    assert not bad, "references outside the repository:\n" + "\n".join(bad)


def test_markdown_names_only_markdown_files_in_the_repository() -> None:
    bad = [b for p in markdown_files() for b in missing_markdown_names(p)]
    assert not bad, "Markdown files named in the docs but not in the repository:\n" + \
        "\n".join(bad)


def _non_markdown_text_files() -> Iterator[Path]:
    return (p for p in text_files() if p.suffix != ".md")


def test_code_names_only_markdown_files_in_the_repository() -> None:
    bad = [b for p in _non_markdown_text_files() for b in missing_markdown_names(p)]
    assert not bad, "Markdown files named in the code but not in the repository:\n" + \
        "\n".join(bad)


def test_readme_lists_the_documentation() -> None:
    readme = REPO / "README.md"
    targets = {(readme.parent / t.partition("#")[0]).resolve() for _, t in links(readme)}
    docs = [p for p in markdown_files() if p.parent.name in ("docs", "deploy")]
    missing = [rel(p) for p in docs if p.resolve() not in targets]
    assert not missing, f"README.md links none of: {missing}"


# -------------------------------------------------------------------- the checker itself
#: built from parts, so that this file names no missing Markdown file and no path upwards
_MD, _UP = ".md", "../"


def test_checker_rules(tmp_path: Path) -> None:
    assert github_slug("Detection in summary.json") == "detection-in-summaryjson"
    assert github_slug("Hybrid mode: the nodes on a real CAN bus") == \
        "hybrid-mode-the-nodes-on-a-real-can-bus"
    assert github_slug("The `nominal` run & its µs costs") == "the-nominal-run--its-µs-costs"
    design = REPO / "docs" / "design.md"
    nowhere = f"docs/nowhere_at_all{_MD}"
    f = tmp_path / f"x{_MD}"
    f.write_text(f"a `boards/bbb_nav.toml` b `runs/<UTC time>-<scenario>` c `/dev/i2c-1` "
                 f"`<out>.partial` `{nowhere}` `harness/run.py:83` "
                 f"`hil-run --board boards/<file>.toml` `tests/test_docs.py::test_checker_rules`"
                 f"\n```\n`docs/in_a_fence{_MD}`\n```\n")
    toks = [t for _, t in path_candidates(f)]
    assert toks == ["boards/bbb_nav.toml", nowhere, "harness/run.py", "tests/test_docs.py"]
    assert [exists_in_repo(t, design.parent) for t in toks] == [True, False, True, True]
    assert exists_in_repo("boards/*.toml", REPO) and not exists_in_repo("boards/*.nope", REPO)
    assert [b.rsplit(": ", 1)[1] for b in missing_markdown_names(f)] == \
        [nowhere, f"docs/in_a_fence{_MD}"]
    up = f"{_UP}{_UP}etc/passwd"
    f = tmp_path / f"y{_MD}"  # a new file: the readers cache by path
    f.write_text(f"[a]({up}) [b](design{_MD}#time-and-the-loop) `[c](no{_MD})`\n"
                 "[d]: https://arxiv.org/abs/2012.09412\n")
    assert [t for _, t in links(f)] == [up, f"design{_MD}#time-and-the-loop",
                                       "https://arxiv.org/abs/2012.09412"]
    assert "time-and-the-loop" in anchors(design)
