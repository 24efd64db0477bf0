"""Task 5: the animation's frames and GIF timing, the arm's geometry, and the command line."""

import math
import pathlib
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from PIL import Image, ImageSequence

import main_task5
from conftest import cli_error, short_config
from dynamics import PARAMETER_SETS
from flexlink.app import config, pipeline
from flexlink.app import limits as gif_limits
from flexlink.present import animation, gif

ROOT = pathlib.Path(__file__).resolve().parents[2]
T, DT = 3.05, 0.005
N = round(T / DT)  # 610 samples


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results folder holding Task 2 and Task 3 for the short horizon, computed once."""
    folder = tmp_path_factory.mktemp("results")
    pipeline.ensure_tracking(short_config(T=T), "task3", folder, log=lambda line: None)
    return folder


def gif_folder(root, *settings):
    """Where main_task5 writes for the short horizon and ``settings``."""
    return short_config(*settings, T=T).folder(root, "task5", "Task5")


def gif_timing(path):
    """``(size, durations [ms])`` of the GIF at ``path`` as Pillow reads it back."""
    with Image.open(path) as im:
        return im.size, [frame.info["duration"] for frame in ImageSequence.Iterator(im)]


def shown_samples(N, skip):
    """Every ``skip``-th sample and the last one, written out independently of ``animation``."""
    return sorted(set(range(0, N, skip)) | {N - 1})


def test_smoke_main_task5_default_fps_plays_in_real_time(results, tmp_path, capsys):
    skip = 12  # 0.06 s of simulation per frame
    assert main_task5.main(["--T", str(T), "--skip", str(skip), "--results", str(results),
                            "--out", str(tmp_path)]) == 0
    folder = gif_folder(tmp_path, ("animation.skip", skip))
    size, durations = gif_timing(folder / "task5_animation.gif")
    assert size == (400, 400)  # 5 x 5 in at 80 dpi
    assert len(durations) == len(shown_samples(N, skip)) == 52
    assert set(durations) == {round(1000 * skip * DT)}  # 60 ms, real time
    assert sum(durations) / 1000 == pytest.approx(N * DT, rel=0.05)
    for name in ("frame_start", "frame_transition", "frame_end"):
        assert (folder / f"{name}.png").stat().st_size > 10_000, name
    out = capsys.readouterr().out
    assert "52 frames of 60 ms" in out and "plays 3.12 s for 3.05 s simulated (+2.3 %)" in out
    assert "recomputing" not in out  # Task 3's closed loop came from its result file


def test_explicit_fps_sets_the_nearest_whole_centisecond(results, tmp_path):
    fps, skip = 15, 60
    assert main_task5.main(["--T", str(T), "--skip", str(skip), "--fps", str(fps), "--results", str(results),
                            "--out", str(tmp_path)]) == 0
    _, durations = gif_timing(gif_folder(tmp_path, ("animation.skip", skip), ("animation.fps", 15.0))
                              / "task5_animation.gif")
    assert len(durations) == len(shown_samples(N, skip)) == 12
    # 1/15 s = 6.67 cs is stored as 7 cs; PillowWriter's own int(1000 / fps) would give 66 ms, i.e. 6 cs
    assert set(durations) == {70}


def test_smoke_main_task5_replays_task4_with_a_torque_bar(tmp_path, capsys):
    assert main_task5.main(["--source", "task4", "--T", str(T), "--skip", "60", "--torque-bar",
                            "--results", str(tmp_path / "res"), "--out", str(tmp_path / "img")]) == 0
    folder = gif_folder(tmp_path / "img", ("animation.source", "task4"), ("animation.skip", 60),
                        ("animation.torque_bar", True))
    _, durations = gif_timing(folder / "task5_animation.gif")
    assert len(durations) == len(shown_samples(N, 60)) and set(durations) == {300}
    out = capsys.readouterr().out
    assert "computing Task 2's optimum (" in out and "computing Task 4's closed loop (" in out


@pytest.mark.parametrize("N_, skip, expected", [(10, 3, [0, 3, 6, 9]), (10, 4, [0, 4, 8, 9]), (5, 10, [0, 4]),
                                                (2, 1, [0, 1])])
def test_frame_indices_take_every_skip_th_sample_and_the_last(N_, skip, expected):
    assert gif.frame_indices(N_, skip).tolist() == expected


@pytest.mark.parametrize(
    "N_, dt, expected",
    [
        (6100, 0.005, 18),  # 0.09 s: 339 + 1 frames; K = 17 (0.085 s) is no whole centisecond
        (610, 0.005, 4),  # 0.02 s, the shortest delay browsers honour; 153 + 1 frames
        (3050, 0.01, 9),  # K = 8 would give 382 frames
        (1000, 0.001, 20),  # K = 10 is a whole centisecond but under the 2 cs minimum
        (100, 0.001, 20),  # the 2 cs minimum, not the frame count, decides
        (6100, 0.003, 20),  # whole centiseconds need K = 10 n; K = 10 gives 611 frames
    ],
)
def test_default_skip_is_the_smallest_real_time_whole_centisecond_frame(N_, dt, expected):
    assert gif.default_skip(N_, dt) == expected


def test_default_skip_without_whole_centiseconds_rounds_within_one_percent():
    dt = math.sqrt(2) * 1e-3  # no multiple is a whole number of centiseconds
    K = gif.default_skip(6100, dt)
    c = 100 * K * dt
    assert abs(c - round(c)) <= 0.01 * c and len(gif.frame_indices(6100, K)) <= 350
    c_prev = 100 * (K - 1) * dt
    assert abs(c_prev - round(c_prev)) > 0.01 * c_prev or len(gif.frame_indices(6100, K - 1)) > 350


@pytest.mark.parametrize("fps, cs", [(10, 10), (1 / 0.09, 9), (15, 7), (100, 1), (0.5, 200)])
def test_frame_delay_is_the_nearest_centisecond(fps, cs):
    assert gif.frame_delay_cs(fps) == cs


@pytest.mark.parametrize("fps", [0, -1, 101, float("nan"), "10"])
def test_the_configuration_refuses_a_bad_fps_before_the_gif_trusts_it(fps):
    # the GIF's code trusts its settings: the range is AnimationSettings', where the value enters
    with pytest.raises(ValueError, match=r"animation.fps must be (a number|finite|>= 0.00152|<= 100)"):
        config.build([("animation.fps", fps, "t")])


@pytest.mark.parametrize("fps", [gif_limits.GIF_MIN_FPS, gif_limits.GIF_MAX_FPS])
def test_the_ends_of_the_fps_range_give_a_delay_a_gif_can_store(fps):
    assert 1 <= gif.frame_delay_cs(fps) <= 100 * gif_limits.GIF_MAX_DELAY_S


@pytest.mark.parametrize("cs", [1, 2, 3, 7, 9, 10, 33])
def test_pillow_writer_stores_the_intended_delay(cs, tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    from benchmarks.bench_gif import writer_fps  # the baseline of the GIF benchmark saves through PillowWriter

    # the naive fps = 1 / 0.03 s is stored as 20 ms: 1000 / fps = 29.999999999999996 is truncated twice
    assert int(int(1000 / (1 / (6 * 0.005))) / 10) == 2
    fig, ax = plt.subplots(figsize=(0.5, 0.5))
    writer = PillowWriter(fps=writer_fps(cs))
    with writer.saving(fig, tmp_path / "a.gif", dpi=40):
        for i in range(3):
            ax.set_facecolor(("red", "green", "blue")[i])  # distinct frames, which Pillow would otherwise merge
            writer.grab_frame()
    plt.close(fig)
    assert gif_timing(tmp_path / "a.gif")[1] == [10 * cs] * 3
    played = gif.read_playback(tmp_path / "a.gif")
    assert played.durations_ms == [10 * cs] * 3 and played.total_s == pytest.approx(0.03 * cs)


def elbow_and_tip(th1, th2, length=1.5):
    elbow = length * np.array([np.sin(th1), -np.cos(th1)])
    return elbow, elbow + length * np.array([np.sin(th1 + th2), -np.cos(th1 + th2)])


def test_arm_scene_places_links_and_joints_by_forward_kinematics():
    params = PARAMETER_SETS[2]  # l1 = l2 = 1.5 m
    t = np.arange(3) * 0.5
    x = np.array([[0.0, 0.0, 0, 0], [0.3, -0.7, 0, 0], [np.pi / 2, -np.pi / 2, 0, 0]])
    x_opt = x + [0.2, 0.1, 0, 0]
    scene = animation.ArmScene(t, x, x_opt, params, "test", config.DEFAULT.animation.size)
    try:
        for k in range(3):
            scene.draw(k)
            for links, hubs, state in ((scene.links, scene.hubs, x[k]),
                                       (scene.ghost_links, scene.ghost_hubs, x_opt[k])):
                elbow, tip = elbow_and_tip(*state[:2])
                # a bar runs from (0, 0) to (l, 0) before its placement
                np.testing.assert_allclose(links[0][1].transform([[0, 0], [1.5, 0]]), [[0, 0], elbow], atol=1e-12)
                np.testing.assert_allclose(links[1][1].transform([[0, 0], [1.5, 0]]), [elbow, tip], atol=1e-12)
                np.testing.assert_allclose([h.center for h in hubs], [[0, 0], elbow], atol=1e-12)
            np.testing.assert_allclose(scene.tip.center, elbow_and_tip(*x[k, :2])[1], atol=1e-12)
            assert len(scene.trace.get_xdata()) == k + 1
            assert scene.label.get_text() == f"t = {0.5 * k:5.2f} s"
        np.testing.assert_allclose(scene.tip.center, [1.5, -1.5], atol=1e-12)  # elbow straight out, forearm down
    finally:
        import matplotlib.pyplot as plt

        plt.close(scene.fig)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--skip", "0"], "--skip: animation.skip must be at least 1, got 0"),
        (["--fps", "-1"], "--fps: animation.fps must be >= 0.0015259, got -1.0"),
        (["--fps", "500"], "--fps: animation.fps must be <= 100, got 500.0"),
        (["--source", "task9"], "--source: animation.source must be one of task3, task4, got 'task9'"),
        (["--gif-dpi", "x"], "argument --gif-dpi: --gif-dpi must be an integer, got 'x'"),
        (["--size", "1,2,3"], "argument --size: --size must be 2 finite numbers a,b, got '1,2,3'"),
        (["--set", "4"], "--set: set must be one of 1, 2, 3, got 4"),
        (["--T", "0.001"], "--T: T must hold at least two samples of dt = 0.005 s, got T = 0.001"),
        (["--T", "0.05", "--skip", "1"],
         "--skip: skip = 1 gives frames of 0.005 s, shorter than the 0.01 s a GIF can show; "
         "choose skip >= 2 or an fps"),
    ],
)
def test_command_line_mistakes_print_one_line_and_exit_2(args, message, tmp_path, capsys):
    status, lines = cli_error(main_task5.main, [*args, "--results", str(tmp_path), "--out", str(tmp_path)], capsys)
    assert status == 2
    assert len(lines) == 1 and message in lines[0], lines
    assert not any(tmp_path.iterdir())  # nothing was computed or written


def test_command_line_mistake_from_the_shell_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "main_task5.py", "--skip", "0", "--results", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    expected = "main_task5.py: error: --skip: animation.skip must be at least 1, got 0"
    assert proc.stderr.strip().splitlines() == [expected]
