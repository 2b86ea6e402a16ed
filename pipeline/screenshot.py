"""Render the Rerun viewer on a job's recording, headless, into a PNG (the README's image).

    python -m pipeline.screenshot outputs/<name>/<job> [--out outputs/viewer.png]

Starts the native viewer that rerun-sdk installs (``rerun --headless``: no window, no display;
it needs a Vulkan driver, on a machine without a GPU Mesa's software one, ``apt-get install
mesa-vulkan-drivers``), opens the recording, waits until it has loaded, and takes two
screenshots through ``rerun.experimental.ViewerClient``: the "Best run" tab as the recording
opens (``sim_time``, paused), and the "Optimiser" tab on the ``iteration`` timeline at
``--iteration``. They are stacked into one PNG, reduced to a 256-colour palette (the viewer's
flat colours lose nothing visible; a third of the size). The viewer's top bar (its menu, and
in a container its software-rendering warnings) is hidden; everything else is as a user
opening the file sees it. The viewer is ended when the image is written, or on any error.
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .io import atomic_path
from .recording import ITERATION_TIMELINE, read_optimiser_record, rerun_executable

#: Seconds the viewer may take to start, and a recording to load.
START_TIMEOUT_S = 30.0
LOAD_TIMEOUT_S = 60.0
#: Seconds to let the views settle once the data is in (the plots fit their ranges to what
#: has arrived; a screenshot taken at once can catch them mid-fit).
SETTLE_S = 3.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _optimiser_tab(blueprint: dict) -> dict:
    """``blueprint`` (as ``ViewerClient.get_blueprint`` reads it) on its second tab, the time
    panel on the ``iteration`` timeline."""
    for entry in blueprint.values():
        container = entry.get("ContainerBlueprint")
        if container and container.get("container_kind") == "Tabs" and len(container.get("contents", [])) > 1:
            container["active_tab"] = container["contents"][1]
    blueprint.setdefault("/time_panel", {}).setdefault("TimePanelBlueprint", {})["timeline"] = ITERATION_TIMELINE
    return blueprint


def screenshot(recording: str | Path, out: str | Path, *, size: tuple[int, int] = (1600, 1000),
               iteration: int | None = None, colors: int = 256) -> Path:
    """Write ``out``: the viewer on ``recording``'s two tabs, one above the other.

    Parameters
    ----------
    recording : str or os.PathLike
        A job folder (its ``recording.rrd``) or an ``.rrd`` file.
    out : str or os.PathLike
        The PNG to write (atomically).
    size : (int, int)
        The viewer's window, in points (pixels at the headless viewer's scale 1).
    iteration : int, optional
        The optimiser tab's time cursor (default: a tenth of the way, when the swarm has
        moved but not yet collapsed onto its best).
    colors : int
        Palette size of the PNG; 0 keeps full colour.

    Returns
    -------
    pathlib.Path
    """
    from PIL import Image
    from rerun.experimental import ViewerClient

    path = Path(recording)
    path = path / "recording.rrd" if path.is_dir() else path
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    if iteration is None:
        try:
            import json

            gains = json.loads((path.parent / "result.json").read_text())["gain_names"]
            iterations = read_optimiser_record(path, gains).iterations
            iteration = int(iterations[max(0, len(iterations) // 10 - 1)]) if len(iterations) else None
        except (OSError, ValueError, KeyError):
            iteration = None
    port = _free_port()
    viewer = subprocess.Popen(
        [rerun_executable(), "--headless", "--port", str(port), "--window-size", f"{size[0]}x{size[1]}",
         "--hide-welcome-screen"],
        # no log notifications over the views (the software renderer's warnings)
        env=dict(os.environ, RUST_LOG="error"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        client = _connect(ViewerClient, f"rerun+http://127.0.0.1:{port}/proxy", viewer)
        client.open(str(path.resolve()))
        deadline = time.monotonic() + LOAD_TIMEOUT_S
        while client.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.2)
        client.run_command("ui.toggle_top_panel")
        time.sleep(SETTLE_S)
        shots = [client.take_screenshot()]
        client.set_blueprint(_optimiser_tab(client.get_blueprint().blueprint), of="recording")
        if iteration is not None:
            client.set_time(ITERATION_TIMELINE, sequence=iteration, play_state="paused")
        time.sleep(SETTLE_S)
        shots.append(client.take_screenshot())
    finally:
        viewer.terminate()
        try:
            viewer.wait(10)
        except subprocess.TimeoutExpired:
            viewer.kill()
            viewer.wait(10)
    images = [Image.open(io.BytesIO(png)).convert("RGB") for png in shots]
    sheet = Image.new("RGB", (max(i.width for i in images), sum(i.height for i in images)))
    y = 0
    for image in images:
        sheet.paste(image, (0, y))
        y += image.height
    if colors:
        sheet = sheet.quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    out = Path(out)
    with atomic_path(out) as tmp:
        sheet.save(tmp, format="PNG", optimize=True)
    return out


def _connect(client_class, url: str, viewer: subprocess.Popen):
    """A client of the viewer at ``url`` once it answers (RuntimeError if it died or never did)."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if viewer.poll() is not None:
            raise RuntimeError(f"the headless viewer exited with status {viewer.returncode} (a Vulkan driver? "
                               "apt-get install mesa-vulkan-drivers)")
        try:
            client = client_class.connect(url)
            client.get_state()
            return client
        except Exception:  # noqa: BLE001 - not listening yet
            if time.monotonic() > deadline:
                raise RuntimeError(f"the headless viewer did not answer at {url} within {START_TIMEOUT_S:g} s") from None
            time.sleep(0.2)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline.screenshot JOB [--out FILE] [--size WxH] [--iteration N]``."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.screenshot", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", type=Path, metavar="JOB", help="a job folder or an .rrd file")
    parser.add_argument("--out", type=Path, default=Path("outputs/viewer.png"), metavar="FILE",
                        help="the PNG to write (default: %(default)s)")
    parser.add_argument("--size", default="1600x1000", metavar="WxH", help="viewer window (default: %(default)s)")
    parser.add_argument("--iteration", type=int, default=None, metavar="N",
                        help="the optimiser tab's iteration (default: a tenth of the way)")
    ns = parser.parse_args(None if argv is None else list(argv))
    try:
        width, height = (int(v) for v in ns.size.lower().split("x"))
    except ValueError:
        parser.error(f"--size must be WxH, got {ns.size!r}")
    try:
        out = screenshot(ns.recording, ns.out, size=(width, height), iteration=ns.iteration)
    except (OSError, RuntimeError) as exc:
        print(f"error: screenshot: {exc}", file=sys.stderr)
        return 1
    print(f"{out}: {out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
