"""``qphybrid run cooperative --html`` opened in a real headless Chromium: it renders, animates, stays offline.

The page of a 0.5 s run (the slide starts at 0.2 s) is opened from disk; its time slider is set to
0.1 s and to the end, and each frame is screenshotted.  The orange box is found in each screenshot by
its colour and compared with where the log's free-flyer configuration (``view__q``, independent of
the page) puts the box's centre, projected by the page's own camera.  Every request the page makes
is recorded: there must be none but the file itself.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from sim.cli import main
from sim.view.html import ROOT
from tests.browser import chromium_path, headless_page

_PROJECT = """([root, points]) => {
    const node = viewer.scene_tree.find(["meshcat", root]).object;
    node.updateMatrixWorld(true);
    viewer.camera.updateMatrixWorld(true);
    const V = viewer.camera.position.constructor, c = viewer.renderer.domElement;
    return points.map(p => {
        const v = node.localToWorld(new V(p[0], p[1], p[2])).project(viewer.camera);
        return [(v.x + 1) / 2 * c.clientWidth, (1 - v.y) / 2 * c.clientHeight];
    });
}"""
_TWO_FRAMES = "new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"


def _orange(image: np.ndarray) -> np.ndarray:
    """Pixels of the see-through orange box (lit, over the table or the background), as a mask."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (r - b > 100) & (r > g + 40) & (g > 80)


def test_the_animation_renders_moves_the_box_and_stays_offline(tmp_path: Path) -> None:
    out = tmp_path / "coop"
    argv = ["run", "cooperative", "--duration", "0.5", "--html", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    page_file = out / "cooperative_computed_torque.html"
    assert page_file.stat().st_size < 5e6
    with np.load(out / "cooperative_computed_torque.npz") as log:
        t, q = log["view__t"], log["view__q"]
    np.testing.assert_allclose(t[-1], 0.5, atol=1e-9)
    times = (0.1, 0.5)
    box = [q[np.argmin(np.abs(t - s)), 14:17].tolist() for s in times]  # the box's free flyer after 2 x 7 arm joints
    assert np.linalg.norm(np.subtract(box[1], box[0])) > 0.09  # the log says the box slid about 12 cm

    requests: list[str] = []
    errors: list[str] = []
    shots = []
    with headless_page(1000, 700) as page:
        page.on("request", lambda r: requests.append(r.url))
        page.on("websocket", lambda ws: requests.append(ws.url))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_file.as_uri())
        page.wait_for_function("window.viewer && viewer.animator && viewer.animator.duration > 0", timeout=30_000)
        # meshcat's Animations controls: the slider spans the run's simulated time, played at time scale 1
        assert abs(page.evaluate("viewer.animator.duration") - t[-1]) < 1e-6
        assert page.evaluate("viewer.animator.mixer.timeScale") == 1.0
        assert page.evaluate("viewer.animator.time_scrubber.__max") == page.evaluate("viewer.animator.duration")
        page.evaluate("viewer.animator.pause()")
        for s in times:
            page.evaluate(f"viewer.animator.time_scrubber.setValue({s})")
            page.evaluate(_TWO_FRAMES)
            shots.append((mpimg.imread(io.BytesIO(page.locator("canvas").screenshot()), format="png") * 255)[..., :3])
        expected = np.array(page.evaluate(_PROJECT, [ROOT, box]))
    assert errors == []
    assert requests == [page_file.as_uri()], f"the page made network requests: {requests}"

    for shot in shots:  # not blank: the scene's colours, the box among them
        assert shot.std() > 10.0 and len(np.unique(shot.reshape(-1, 3).astype(np.uint8), axis=0)) > 200
    masks = [_orange(s) for s in shots]
    assert all(m.sum() > 2000 for m in masks), [int(m.sum()) for m in masks]
    centroids = np.array([np.argwhere(m).mean(axis=0)[::-1] for m in masks])  # (x, y) pixels
    np.testing.assert_allclose(centroids, expected, atol=30.0)
    moved, predicted = centroids[1] - centroids[0], expected[1] - expected[0]
    assert np.linalg.norm(predicted) > 25.0  # the slide is visible on screen
    assert np.linalg.norm(moved - predicted) < 0.3 * np.linalg.norm(predicted), (moved, predicted)
    # the frames differ where the box went: most box pixels of the first frame or the second changed
    changed = np.abs(shots[1] - shots[0]).sum(axis=2) > 30
    swept = masks[0] ^ masks[1]
    assert changed[swept].mean() > 0.9


def test_a_missing_browser_fails_with_how_to_install_it(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("QPHYBRID_CHROMIUM", str(tmp_path / "no-chromium"))
    with pytest.raises(pytest.fail.Exception, match=r"needs Chromium, not found .*apt-get install -y chromium"):
        chromium_path()
