"""Task 5's renderer: blitted frames against full redraws, the global palette, GIF timing, sizes, the
torque bar, still formats and atomic writes. Short synthetic trajectories (401 samples) keep it fast."""

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image, ImageSequence

from dynamics import PARAMETER_SETS
from flexlink.app import config
from flexlink.present import animation, gif, style

PARAMS = PARAMETER_SETS[1]
GIF_DPI, GIF_SIZE = config.DEFAULT.animation.dpi, config.DEFAULT.animation.size  # the configuration's defaults
DT = 0.005
N = 401  # 2.005 s; the default skip is 4 (20 ms frames): 101 frames
TITLE = "test animation"
PIXEL_SAMPLES = (0, 10, 30, 45, 55, 65, 80, 100)  # frame positions: first, transition, last


def trajectory(N=N, dt=DT):
    """A smooth swing from hanging (with a small oscillation) to theta = (pi/2, -pi/2); the optimum a bit off."""
    t = np.arange(N) * dt
    T = t[-1]
    s = np.clip((t - 0.15 * T) / (0.7 * T), 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    x = np.zeros((N, 4))
    x[:, 0] = 0.2 * np.sin(6 * t / T) * (1 - s) + s * np.pi / 2
    x[:, 1] = -s * np.pi / 2
    x[:, 2:] = np.gradient(x[:, :2], dt, axis=0)
    x_opt = x.copy()
    x_opt[:, 0] += 0.08 * np.sin(4 * t / T)
    x_opt[:, 1] -= 0.05
    return t, x, x_opt


def torque_of(t):
    u = 5 * np.sin(4 * t[:-1] / t[-1])  # (N - 1,), from 0 up to 5 N m and back down
    return u, u + 0.5, -4.0, 6.0


def render(folder, log=None, **kw):
    t, x, x_opt = trajectory()
    lines = []
    kw = {"dpi": GIF_DPI, "size": GIF_SIZE, **kw}
    r = animation.animate(t, x, x_opt, PARAMS, DT, TITLE, folder, log=lines.append if log is None else log, **kw)
    return r, lines


def gif_frames(path):
    """Every frame of the GIF at ``path`` as Pillow composes it, ``(H, W, 3)`` ints."""
    with Image.open(path) as im:
        return [np.asarray(frame.convert("RGB"), dtype=int) for frame in ImageSequence.Iterator(im)]


def gif_palette(path):
    with Image.open(path) as im:
        palette = Image.new("P", (1, 1))
        palette.putpalette(im.getpalette("RGB"), "RGB")
        return palette


def full_redraw(scene, k):
    """The plain way: every artist drawn again. ``(H, W, 3)`` ints."""
    scene.draw(k)
    scene.fig.canvas.draw()
    return np.asarray(scene.fig.canvas.buffer_rgba())[..., :3].astype(int)


# the tests of the default GIF share it: one worker renders it once
pytestmark = pytest.mark.xdist_group("default-gif")


@pytest.fixture(scope="module")
def default_gif(tmp_path_factory):
    """The default animation of the synthetic trajectory, with three stills in three formats."""
    folder = tmp_path_factory.mktemp("task5")
    t, _, _ = trajectory()
    r, lines = render(folder, stills={"start": t[0], "middle": t[N // 2], "end": t[-1]},
                      formats=("png", "pdf", "svg"))
    return r, lines, folder


@pytest.fixture
def scene():
    t, x, x_opt = trajectory()
    s = animation.ArmScene(t, x, x_opt, PARAMS, TITLE, GIF_SIZE)
    s.fig.set_dpi(GIF_DPI)
    yield s
    plt.close(s.fig)


def test_gif_frames_match_a_full_redraw_up_to_the_palette(default_gif, scene):
    r, _, _ = default_gif
    frames = gif_frames(r.gif)
    assert len(frames) == len(r.frames) == 101
    palette = gif_palette(r.gif)
    for i in PIXEL_SAMPLES:
        full = full_redraw(scene, r.frames[i])
        diff = np.abs(frames[i] - full)
        # measured: mean 0.28, max 14 (the error of the 255-colour palette)
        assert diff.mean() < 1.0 and diff.max() <= 40, (i, diff.mean(), diff.max())
        # exactly the full redraw mapped onto the GIF's palette: blitting and the GIF writer add nothing
        mapped = np.asarray(gif.to_palette(Image.fromarray(full.astype(np.uint8)), palette).convert("RGB"))
        np.testing.assert_array_equal(frames[i], mapped, err_msg=f"frame {i}")
    # the arm moves: every sampled frame differs from the next one in many pixels
    for a, b in zip(PIXEL_SAMPLES[:-1], PIXEL_SAMPLES[1:]):
        assert np.count_nonzero(np.any(frames[a] != frames[b], axis=-1)) > 200, (a, b)


def test_blitted_frames_equal_a_full_redraw_exactly(scene):
    renderer = animation.FrameRenderer(scene, GIF_DPI)
    frames = gif.frame_indices(N, gif.default_skip(N, DT))
    blitted = {k: np.asarray(renderer.frame(k), dtype=int) for k in frames[list(PIXEL_SAMPLES)]}
    for k, image in blitted.items():
        full = full_redraw(scene, k)  # measured: identical pixels
        assert np.abs(image - full).max() == 0, k
    # the arm moves: the transition and the end differ from the start and from each other
    first, middle, last = blitted[frames[0]], blitted[frames[55]], blitted[frames[-1]]
    assert np.abs(middle - first).mean() > 0.5 and np.abs(last - middle).mean() > 0.5
    # the ghost's blue outline shows beside the arm (the lower half of the picture: no legend there)
    blue = middle[200:, :, 2] - middle[200:, :, 0] > 60
    assert np.count_nonzero(blue) > 30


def test_the_blitted_trace_grows_along_the_tip_path(scene):
    renderer = animation.FrameRenderer(scene, GIF_DPI)
    frames = {k: np.asarray(renderer.frame(k), dtype=int) for k in (0, 200, N - 1)}

    def on_trace(image, k):
        """Whether the pixels around the tip's position at sample ``k`` hold the (orange-red) trace."""
        px, py = scene.ax.transData.transform(scene.actual[k, 2])
        row, col = int(image.shape[0] - py), int(px)
        around = image[row - 1:row + 2, col - 1:col + 2]
        return bool(np.any(around[..., 0] - around[..., 2] > 80))

    past, future = range(60, 200, 20), range(260, 320, 20)
    assert not any(on_trace(frames[0], k) for k in [*past, *future])
    assert all(on_trace(frames[200], k) for k in past) and not any(on_trace(frames[200], k) for k in future)
    assert all(on_trace(frames[N - 1], k) for k in [*past, *future])


def test_a_static_artist_above_the_moving_ones_is_refused(scene):
    from matplotlib.patches import Circle

    scene.ax.add_patch(Circle((1.5, 1.5), 0.1, zorder=20))
    with pytest.raises(RuntimeError, match="static artist"):
        animation.FrameRenderer(scene, GIF_DPI)


def test_white_background_stays_exactly_white(default_gif, scene):
    r, _, _ = default_gif
    frames = gif_frames(r.gif)
    assert all(f[0, 0].tolist() == [255, 255, 255] and f[-1, -1].tolist() == [255, 255, 255] for f in frames)
    # the axes background between grid lines, away from the arm and the labels
    col, row = scene.ax.transData.transform((-1.5, 1.5))
    row = scene.fig.canvas.get_width_height()[1] - row
    for f in frames:
        assert f[int(row), int(col)].tolist() == [255, 255, 255]


def test_global_palette_keeps_white_and_leaves_one_index_free():
    images = [Image.new("RGB", (8, 8), (253, 254, 255)), Image.new("RGB", (8, 8), (200, 10, 10))]
    colors = gif.global_palette(images).getpalette("RGB")
    entries = {tuple(colors[i:i + 3]) for i in range(0, len(colors), 3)}
    assert (255, 255, 255) in entries and (253, 254, 255) not in entries  # near-white snapped to white
    assert len(colors) // 3 <= 255


def test_default_timing_plays_in_real_time_in_whole_centiseconds(default_gif):
    r, _, _ = default_gif
    played = gif.read_playback(r.gif)
    assert r.skip == gif.default_skip(N, DT) == 4 and r.frame_ms == 20
    assert played.durations_ms == [20] * len(r.frames)
    assert all(d % 10 == 0 for d in played.durations_ms)
    assert played.total_s == pytest.approx(N * DT, rel=0.01)  # 2.02 s for 2.005 s


@pytest.mark.parametrize("fps, ms", [(15, 70), (1 / (6 * DT), 30), (100, 10)])
def test_explicit_fps_gives_the_nearest_whole_centisecond(fps, ms, tmp_path):
    # 1 / (6 dt) is the rate that PillowWriter's int(1000 / fps) stored as 20 ms
    r, _ = render(tmp_path, skip=40, fps=fps)
    played = gif.read_playback(r.gif)
    assert r.frame_ms == ms and played.durations_ms == [ms] * len(gif.frame_indices(N, 40)) == [ms] * 11


@pytest.mark.parametrize("size, dpi, pixels", [((5, 5), 80, (400, 400)), ((3, 2), 50, (150, 100)),
                                               ((8, 6), 150, (1200, 900))])
def test_size_and_dpi_give_the_pixel_size(size, dpi, pixels, tmp_path):
    r, _ = render(tmp_path, skip=100, size=size, dpi=dpi)
    with Image.open(r.gif) as im:
        assert im.size == pixels and im.n_frames == 5


def bar_region(scene):
    """``(rows, cols)`` slices of the torque axes in the canvas buffer."""
    box = scene.torque_ax.get_window_extent()
    H = scene.fig.canvas.get_width_height()[1]
    return slice(int(H - box.y1), int(math.ceil(H - box.y0))), slice(int(box.x0), int(math.ceil(box.x1)))


def test_torque_bar_appears_and_follows_the_torque(scene):
    t, x, x_opt = trajectory()
    u, u_opt, u_min, u_max = torque_of(t)
    with_bar = animation.ArmScene(t, x, x_opt, PARAMS, TITLE, GIF_SIZE, torque=(u, u_opt, u_min, u_max))
    try:
        renderer = animation.FrameRenderer(with_bar, GIF_DPI)
        plain = animation.FrameRenderer(scene, GIF_DPI)
        rows, cols = bar_region(with_bar)
        k_small, k_large = 0, int(np.argmax(u))  # u = 0 and u = 5 N m
        frames = {k: np.asarray(renderer.frame(k), dtype=int) for k in (k_small, k_large)}
        without = np.asarray(plain.frame(k_large), dtype=int)
        assert frames[k_large].shape == without.shape == (400, 400, 3)
        assert np.count_nonzero(np.any(frames[k_large][rows, cols] != without[rows, cols], axis=-1)) > 100
        # the filled bar: pixels of the actual arm's face colour inside the bar's axes
        face = np.round(255 * np.array(with_bar.torque_fill.get_facecolor()[:3]))

        def filled(image):
            return np.count_nonzero(np.all(np.abs(image[rows, cols] - face) <= 30, axis=-1))

        assert filled(frames[k_small]) < 20 < 200 < filled(frames[k_large])
        # the bar, the optimal marker and the bounds are where the torque says, and blitting draws them exactly
        assert with_bar.torque_fill.get_height() == pytest.approx(u[k_large])
        assert with_bar.torque_marker.get_ydata()[0] == pytest.approx(u_opt[k_large])
        full = full_redraw(with_bar, k_large)
        assert np.abs(np.asarray(renderer.frame(k_large), dtype=int) - full).max() == 0
    finally:
        plt.close(with_bar.fig)


def test_torque_through_animate(tmp_path):
    t, _, _ = trajectory()
    u, u_opt, u_min, u_max = torque_of(t)
    r, _ = render(tmp_path / "bar", skip=40, torque=(np.append(u, u[-1]), u_opt, u_min, math.inf))  # (N,) too
    plain, _ = render(tmp_path / "plain", skip=40)
    assert not np.array_equal(gif_frames(r.gif)[5], gif_frames(plain.gif)[5])
    # bounds that vary in time move with the frames (and are blitted); constant arrays count as constants
    varying = animation.Torque.from_arrays((u, u_opt, u_min - t[:-1], np.full(N, u_max)), N)
    assert varying.u_max == u_max and varying.u_min.shape == (N,)
    moving, _ = render(tmp_path / "moving", skip=40, torque=varying)
    frames = gif_frames(moving.gif)
    assert len(frames) == 11 and not np.array_equal(frames[0], frames[-1])


def test_stills_in_every_format_with_their_headers(default_gif):
    r, _, folder = default_gif
    headers = {"png": (b"\x89PNG",), "pdf": (b"%PDF",), "svg": (b"<?xml", b"<svg")}
    assert set(r.still_files) == {"start", "middle", "end"}
    for name, paths in r.still_files.items():
        assert [p.suffix for p in paths] == [".png", ".pdf", ".svg"]
        assert r.still_files[name][0] == paths[0] == folder / f"{name}.png"  # what main_task5.py prints
        for path in paths:
            assert path.read_bytes().startswith(headers[path.suffix[1:]]), path
    with Image.open(r.still_files["start"][0]) as im:
        assert im.size == (5 * style.DPI,) * 2  # 5 x 5 in at style.DPI, the default still_dpi


def test_still_dpi_sets_the_stills_pixels(tmp_path):
    r, _ = render(tmp_path, skip=100, stills={"a": 0.0}, still_dpi=40)
    with Image.open(r.still_files["a"][0]) as im:
        assert im.size == (200, 200)


def test_stills_are_the_same_bytes_on_every_run(tmp_path):
    first, _ = render(tmp_path / "a", skip=100, stills={"a": 0.0}, still_dpi=40, formats=("pdf", "svg"))
    second, _ = render(tmp_path / "b", skip=100, stills={"a": 0.0}, still_dpi=40, formats=("pdf", "svg"))
    for p, q in zip(first.still_files["a"], second.still_files["a"]):
        assert p.read_bytes() == q.read_bytes(), p.name  # no creation dates in the files


def test_no_temporary_file_is_left_behind(default_gif):
    _, _, folder = default_gif
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(["task5_animation.gif"] + [f"{n}.{f}" for n in ("start", "middle", "end")
                                                     for f in ("png", "pdf", "svg")])
    assert not [p for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_one_log_line_and_no_progress_off_a_terminal(default_gif, tmp_path, capfd):
    r, lines, _ = default_gif
    assert lines == ["rendering 101 frames (one in 4 of 401 samples, 20 ms each) at 80 dpi"]
    assert r.render_time_s > 0
    render(tmp_path, skip=100)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""  # the progress bar is silent when stderr is no terminal
