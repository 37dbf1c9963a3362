"""The course build: solutions/ -> lessons/ (interfuser_lite.course.build)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from interfuser_lite.__main__ import main
from interfuser_lite.course import build

REPO = Path(__file__).resolve().parents[1]

SOLVED_CELL = '''import numpy as np

def point_cells(points, cell_m):
    """Rows and columns of each point.

    points: (N, 3) [m], ego frame.
    """
    rows = np.floor(points[:, 0] / cell_m)
    ### BEGIN SOLUTION "points to cells"
    cols = np.floor(points[:, 1] / cell_m)
    return rows, cols
    ### END SOLUTION

def total(bev):
    ### BEGIN SOLUTION "the total channel"
    return bev.sum(0)
    ### END SOLUTION'''


def _notebook(cells: list[tuple[str, str]], with_outputs: bool = False) -> dict:
    nb_cells = []
    for kind, src in cells:
        cell = {"cell_type": kind, "metadata": {"collapsed": False, "tags": ["x"]}, "source": src}
        if kind == "code":
            cell["execution_count"] = 7 if with_outputs else None
            cell["outputs"] = ([{"output_type": "stream", "name": "stdout", "text": "hello\n"}]
                               if with_outputs else [])
        nb_cells.append(cell)
    return {"cells": nb_cells, "metadata": {"kernelspec": {"name": "other", "display_name": "x", "language": "python"}},
            "nbformat": 4, "nbformat_minor": 2}


@pytest.fixture()
def course_dirs(tmp_path: Path) -> tuple[Path, Path]:
    sol, les = tmp_path / "solutions", tmp_path / "lessons"
    sol.mkdir()
    nb = _notebook([("markdown", "# Lesson 7\nSome prose."), ("code", SOLVED_CELL),
                    ("code", "check.point_cells(point_cells)")], with_outputs=True)
    (sol / "07_demo.ipynb").write_text(json.dumps(nb))
    return sol, les


# ---------------------------------------------------------------- task 1: stubbing regions
def test_regions_become_numbered_stubs_keeping_signature_and_docstring(course_dirs):
    sol, les = course_dirs
    build.build(sol, les)
    lesson = json.loads((les / "07_demo.ipynb").read_text())
    src = "".join(lesson["cells"][1]["source"])
    assert 'raise NotImplementedError("Lesson 07, task 1: points to cells")' in src
    assert 'raise NotImplementedError("Lesson 07, task 2: the total channel")' in src
    assert "def point_cells(points, cell_m):" in src and "points: (N, 3) [m], ego frame." in src
    assert "rows = np.floor" in src            # code before the region stays
    assert "cols = np.floor" not in src and "bev.sum(0)" not in src
    assert "### BEGIN SOLUTION" not in src and "### END SOLUTION" not in src
    # The stub sits at the marker's indentation, so the cell still compiles.
    compile(src, "lesson", "exec")
    assert "    raise NotImplementedError" in src


def test_stubbed_function_raises_not_implemented_and_solution_runs(course_dirs):
    sol, les = course_dirs
    build.build(sol, les)
    ns_lesson, ns_solution = {}, {}
    exec("".join(json.loads((les / "07_demo.ipynb").read_text())["cells"][1]["source"]), ns_lesson)
    exec("".join(json.loads((sol / "07_demo.ipynb").read_text())["cells"][1]["source"]), ns_solution)
    import numpy as np

    with pytest.raises(NotImplementedError, match="Lesson 07, task 1: points to cells"):
        ns_lesson["point_cells"](np.zeros((2, 3)), 0.5)
    rows, cols = ns_solution["point_cells"](np.ones((2, 3)), 0.5)
    assert rows.tolist() == [2.0, 2.0]


# ---------------------------------------------------------------- task 2: normalised, deterministic
def test_outputs_stripped_and_metadata_normalised_in_both_dirs(course_dirs):
    sol, les = course_dirs
    build.build(sol, les)
    for path in (sol / "07_demo.ipynb", les / "07_demo.ipynb"):
        nb = json.loads(path.read_text())
        assert nb["metadata"]["kernelspec"]["name"] == "python3"
        assert (nb["nbformat"], nb["nbformat_minor"]) == (4, 5)
        for i, cell in enumerate(nb["cells"]):
            assert cell["id"] == f"cell-{i:03d}"
            assert cell["metadata"] == {"tags": ["x"]}
            if cell["cell_type"] == "code":
                assert cell["outputs"] == [] and cell["execution_count"] is None


def test_build_is_deterministic_and_idempotent(course_dirs, tmp_path):
    sol, les = course_dirs
    assert build.build(sol, les)                       # first build writes both files
    first = {p.name: p.read_bytes() for p in (*sol.glob("*.ipynb"), *les.glob("*.ipynb"))}
    assert build.build(sol, les) == []                 # nothing left to change
    second = {p.name: p.read_bytes() for p in (*sol.glob("*.ipynb"), *les.glob("*.ipynb"))}
    assert first == second
    text = (les / "07_demo.ipynb").read_text()
    assert text == build.dumps(json.loads(text))       # sorted keys, fixed indent
    assert not list(les.glob("*.tmp")) and not list(sol.glob("*.tmp"))


# ---------------------------------------------------------------- task 3: --check
def test_check_names_the_stale_notebook(course_dirs, capsys):
    sol, les = course_dirs
    args = ["course", "build", "--solutions", str(sol), "--lessons", str(les)]
    assert main(args + ["--check"]) == 1               # never built
    assert "07_demo.ipynb: missing" in capsys.readouterr().err
    assert main(args) == 0
    assert main(args + ["--check"]) == 0
    # An edited solution makes its lesson stale.
    nb = json.loads((sol / "07_demo.ipynb").read_text())
    nb["cells"][0]["source"] = ["# Lesson 7, edited\n"]
    (sol / "07_demo.ipynb").write_text(build.dumps(nb))
    assert main(args + ["--check"]) == 1
    err = capsys.readouterr().err
    assert f"{les / '07_demo.ipynb'}: out of date" in err
    # Outputs left in a solution are reported too.
    main(args)
    nb = json.loads((sol / "07_demo.ipynb").read_text())
    nb["cells"][1]["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["x\n"]}]
    (sol / "07_demo.ipynb").write_text(build.dumps(nb))
    assert main(args + ["--check"]) == 1
    assert "not normalised" in capsys.readouterr().err


def test_orphan_lesson_is_stale_and_removed(course_dirs):
    sol, les = course_dirs
    build.build(sol, les)
    (les / "09_gone.ipynb").write_text("{}")
    assert any("09_gone.ipynb: has no source" in r for r in build.stale(sol, les))
    build.build(sol, les)
    assert not (les / "09_gone.ipynb").exists()


# ---------------------------------------------------------------- task 4: malformed sources
@pytest.mark.parametrize("src, message", [
    ("def f():\n    ### BEGIN SOLUTION \"a\"\n    return 1\n", "has no END SOLUTION"),
    ("def f():\n    return 1\n    ### END SOLUTION\n", "END SOLUTION without a BEGIN"),
    ("def f():\n    ### BEGIN SOLUTION\n    return 1\n    ### END SOLUTION\n", "task title in quotes"),
    ("def f():\n    ### BEGIN SOLUTION \"a\"\n    ### BEGIN SOLUTION \"b\"\n    ### END SOLUTION\n", "inside another"),
    ("x = 1  ### BEGIN SOLUTION \"a\"\n", "stand alone"),
])
def test_malformed_markers_raise_clear_errors(tmp_path, src, message):
    sol = tmp_path / "solutions"
    sol.mkdir()
    (sol / "03_bad.ipynb").write_text(json.dumps(_notebook([("code", src)])))
    with pytest.raises(ValueError, match=message):
        build.build(sol, tmp_path / "lessons")


def test_markers_in_markdown_and_bad_names_are_rejected(tmp_path):
    sol = tmp_path / "solutions"
    sol.mkdir()
    (sol / "03_md.ipynb").write_text(json.dumps(_notebook([("markdown", '### BEGIN SOLUTION "a"\n### END SOLUTION')])))
    with pytest.raises(ValueError, match="code cells only"):
        build.build(sol, tmp_path / "lessons")
    (sol / "03_md.ipynb").unlink()
    (sol / "Lesson-3.ipynb").write_text(json.dumps(_notebook([])))
    with pytest.raises(ValueError, match="NN_lower_case_name"):
        build.build(sol, tmp_path / "lessons")


def test_missing_solutions_dir_is_a_clear_error(tmp_path, capsys):
    assert main(["course", "build", "--solutions", str(tmp_path / "nope"), "--lessons", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err


# ---------------------------------------------------------------- task 5: the committed course
def test_committed_lessons_are_in_sync_with_solutions():
    reasons = build.stale()
    assert not reasons, "run `python -m interfuser_lite course build`:\n" + "\n".join(reasons)


def test_committed_notebooks_have_no_outputs_and_the_python3_kernel():
    paths = sorted((REPO / "solutions").glob("*.ipynb")) + sorted((REPO / "lessons").glob("*.ipynb"))
    for path in paths:
        nb = json.loads(path.read_text())
        assert nb["metadata"]["kernelspec"]["name"] == "python3", path
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert cell["outputs"] == [] and cell["execution_count"] is None, path


def test_cli_check_runs_as_a_module():
    done = subprocess.run([sys.executable, "-m", "interfuser_lite", "course", "build", "--check"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


# ---------------------------------------------------------------- task 6: lesson frames (course.samples)
def _fake_sample(root: Path) -> None:
    """A two-shard sample in the data set's format, raw sensors kept for frames 0 and 2 of each shard."""
    import numpy as np

    from interfuser_lite.data import ACTOR_DTYPE

    shards = []
    for k in range(2):
        n, raw = 3, np.array([0, 2], np.int32)
        actors = np.zeros(4 + k, ACTOR_DTYPE)
        actors["frame"] = [0, 2, 2, 2, 1][: 4 + k]
        actors["x_ego"], actors["length"], actors["width"] = 10.0, 4.0, 2.0
        pts = [np.full((5 + j, 4), 10 * k + j, np.float16) for j in range(2)]
        arrays = {"raw_frame": raw, "rgb_front": np.full((2, 300, 400, 3), k, np.uint8),
                  "rgb_left": np.zeros((2, 300, 400, 3), np.uint8), "rgb_right": np.zeros((2, 300, 400, 3), np.uint8),
                  "lidar_points": np.concatenate(pts), "lidar_offsets": np.array([0, 5, 11]),
                  "actors": actors, "ego_pose": np.zeros((n, 3)), "t_s": np.arange(n) * 0.5,
                  "town": np.array(f"town0{k + 1}"), "weather": np.array("clear_noon")}
        np.savez(root / f"shard-{k:05d}.npz", **arrays)
        shards.append({"file": f"shard-{k:05d}.npz", "frames": n})
    (root / "manifest.json").write_text(json.dumps({"config": {"raw": True}, "shards": shards}))


def test_sample_frames_index_the_frames_with_raw_sensors(tmp_path):
    from interfuser_lite.course import samples

    _fake_sample(tmp_path)
    f = samples.sample_frame(3, tmp_path)          # shard 1, raw slot 1 = frame 2
    assert f["town"] == "town02" and f["t_s"] == 1.0 and f["rgb_front"].shape == (300, 400, 3)
    assert f["lidar"].dtype.name == "float32" and f["lidar"].shape == (6, 4) and f["lidar"][0, 0] == 11
    assert len(f["actors"]) == 3 and set(f["actors"]["frame"]) == {2}
    assert samples.busiest_index(tmp_path) in (1, 3)  # frame 2 of either shard holds 3 actors
    with pytest.raises(ValueError, match="4 frames with raw sensors"):
        samples.sample_frame(4, tmp_path)


def test_expert_drive_records_frames_and_boxes_are_drawn():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from interfuser_lite.course import samples

    frames = samples.expert_drive(frames=2, sensors=False)
    assert len(frames) == 2 and frames[1]["t_s"] == pytest.approx(0.5)
    from interfuser_lite.data import ACTOR_DTYPE

    actors = np.zeros(3, ACTOR_DTYPE)
    actors["x_ego"], actors["y_ego"] = [10.0, 40.0, 5.0], [2.0, 0.0, -20.0]   # in, too far, too far right
    actors["length"], actors["width"] = 4.0, 2.0
    fig, ax = plt.subplots()
    assert samples.draw_actor_boxes(ax, actors) == 1
    (box,) = ax.patches
    xy = box.get_xy()[:4]                      # the polygon repeats its first vertex
    assert np.allclose(xy[:, 1].mean(), 10.0) and np.allclose(xy[:, 0].mean(), -2.0)   # 2 m left -> x_plot -2
    plt.close(fig)
