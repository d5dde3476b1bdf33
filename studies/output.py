"""Writing a study's results: tables, figures, manifest, all or nothing.

A study's folder is first written in full next to its final place and then
swapped in with ``os.replace``, so a reader never sees a half-written folder
that looks complete, and an interrupted run leaves the previous results intact.
Single files (the index) are written to a temporary name and replaced likewise.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import tempfile
from collections import Counter
from importlib import metadata
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from studies.engine import json_ready  # noqa: E402
from studies.registry import Study, StudyOutput  # noqa: E402

DEPENDENCIES = ("casadi", "numpy", "pandas", "matplotlib", "scipy", "tqdm")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder (mode as the umask
    gives a new file, 0644 by default)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def versions() -> dict[str, str]:
    """Python, this package and its dependencies' versions."""
    found = {"python": platform.python_version()}
    for name in ("tether-lowthrust-ocp", *DEPENDENCIES):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def git_revision() -> str:
    """The working tree's git revision (with '+dirty' when modified), or 'unknown'."""
    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev + ("+dirty" if dirty else "")) if rev else "unknown"


def write_study(out_dir: Path, study: Study, output: StudyOutput, manifest: dict) -> Path:
    """Write every table and figure of one study, then swap the folder into place."""
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / study.name
    tmp = Path(tempfile.mkdtemp(prefix=f".{study.name}.partial.{os.getpid()}.", dir=out_dir))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
        files = []
        for name, table in output.tables.items():
            table.to_csv(tmp / f"{name}.csv", index=False)
            (tmp / f"{name}.md").write_text(table.to_markdown(index=False, floatfmt=".6g") + "\n")
            (tmp / f"{name}.tex").write_text(table.to_latex(index=False, float_format="%.6g"))
            files += [f"{name}.csv", f"{name}.md", f"{name}.tex"]
        for name, fig in output.figures.items():
            fig.savefig(tmp / f"{name}.png", dpi=130, bbox_inches="tight")
            fig.savefig(tmp / f"{name}.pdf", bbox_inches="tight")
            plt.close(fig)
            files += [f"{name}.png", f"{name}.pdf"]
        readme = [f"# {study.name}: {study.title}", "", f"Reproduces: {study.reproduces}", ""]
        if output.summary:
            readme += [output.summary, ""]
        (tmp / "README.md").write_text("\n".join(readme))
        manifest = {**manifest, "files": files + ["README.md", "manifest.json"], "cases": output.cases}
        (tmp / "manifest.json").write_text(json.dumps(json_ready(manifest), indent=2, allow_nan=False))
        old = None
        if final.exists():
            old = out_dir / f".{study.name}.old"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def remove_stale(out_dir: Path) -> list[Path]:
    """Remove the ``.NAME.partial.PID.*`` folders of runs that are no longer alive (killed ones)."""
    removed = []
    for folder in out_dir.glob(".*.partial.*") if out_dir.is_dir() else ():
        pid = folder.name.split(".partial.", 1)[1].split(".", 1)[0]
        if folder.is_dir() and not (pid.isdigit() and _alive(int(pid))):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return pid != 0


def case_counts(cases: list[dict]) -> str:
    """'N cases (k not converged[, j refused][, f failed])' from the records' ``status``.

    Refused records are inputs outside the model's domain, kept as rows that say so;
    failed ones raised or have no status.  Neither is a solver's non-convergence.
    """
    counts = Counter(c.get("status", "failed") for c in cases)
    extra = "".join(f", {counts[s]} {s}" for s in ("refused", "failed") if counts[s])
    return f"{len(cases)} cases ({counts['not_converged']} not converged{extra})"


def write_index(out_dir: Path) -> Path:
    """``index.md``: every study folder's README, tables and figures in one page."""
    lines = ["# Results", "", "Every study in this folder, with its tables and figures.", ""]
    for folder in sorted(p for p in out_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        manifest_path = folder / "manifest.json"
        if not manifest_path.exists():
            continue
        manifest = json.loads(manifest_path.read_text())
        lines += [f"## {folder.name}: {manifest.get('title', '')}", "",
                  f"Reproduces: {manifest.get('reproduces', '')}. {case_counts(manifest.get('cases', []))}."
                  f" Wall time {manifest.get('wall_time_s', 0):.1f} s.", ""]
        readme = (folder / "README.md").read_text().split("\n", 3)
        if len(readme) > 3 and readme[3].strip():
            lines += [readme[3].strip(), ""]
        for name in manifest.get("files", []):
            if name.endswith(".md") and name != "README.md":
                lines += [f"### {name[:-3]}", "", (folder / name).read_text(), ""]
        for name in manifest.get("files", []):
            if name.endswith(".png"):
                lines += [f"![{name[:-4]}]({folder.name}/{name})", ""]
    path = out_dir / "index.md"
    atomic_write_text(path, "\n".join(lines))
    return path
