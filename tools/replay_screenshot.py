"""
A real screenshot of the Rerun viewer showing a replay recording (the README picture).

    python tools/replay_screenshot.py runs/<timestamp>/rig.rrd [-o docs/images/replay.png]

Runs the native viewer (`rerun --screenshot-to`) under a private Xvfb display with Mesa's
software renderer, on loopback only, then scales the picture down to --width pixels. The
viewer would start playing from the first sample, before the first sweep point has a spectrum;
so the recording's own layout is sent again, from the same code, with the time cursor at the
end (`following`), in a second file opened beside it. Needs
Xvfb and Mesa (Debian: `apt-get install xvfb mesa-vulkan-drivers libgl1-mesa-dri`); about 15 s
on the development machine.
"""
from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def free_display() -> int:
    for n in range(90, 200):
        if not Path(f'/tmp/.X11-unix/X{n}').exists() and not Path(f'/tmp/.X{n}-lock').exists():
            return n
    raise RuntimeError('no free X display number')


def cursor_at_end_blueprint(rrd: Path, out: Path) -> None:
    """Write ``out``: the replay layout of what ``rrd`` holds, with the cursor at the end."""
    import rerun as rr
    from rerun.chunk import RrdReader
    sys.path.insert(0, str(REPO))
    from gear_rig_sim.viz.rerun_layout import APP_ID, SPECTRUM, WATERFALL, blueprint
    paths = {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}
    directions = tuple(d for d in ('up', 'down') if f'/{WATERFALL}/{d}' in paths)
    bp = blueprint(any(p.startswith('/sweep') for p in paths),
                   any(p.startswith('/gears') for p in paths), None,
                   any(p.startswith('/clutch') for p in paths),
                   directions if f'/{SPECTRUM}' in paths else (), play_state='following')
    rec = rr.RecordingStream(APP_ID)             # a blueprint belongs to the application id
    rec.save(out)
    rec.send_blueprint(bp, make_active=True)
    rec.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('rrd', help='the .rrd to show (e.g. the demo\'s rig.rrd)')
    ap.add_argument('-o', '--output', default=str(REPO / 'docs' / 'images' / 'replay.png'))
    ap.add_argument('--window', default='1400x900', help='viewer window size')
    ap.add_argument('--width', type=int, default=1400, help='width of the saved picture')
    args = ap.parse_args(argv)
    xvfb = shutil.which('Xvfb')
    if not xvfb:
        print('replay_screenshot: Xvfb not found (apt-get install xvfb mesa-vulkan-drivers '
              'libgl1-mesa-dri)', file=sys.stderr)
        return 2
    rerun = Path(sys.executable).parent / 'rerun'
    display = free_display()
    w, h = args.window.split('x')
    server = subprocess.Popen([xvfb, f':{display}', '-screen', '0', f'{w}x{h}x24', '-nolisten',
                               'tcp'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp) / 'shot.png'
            layout = Path(tmp) / 'layout.rrd'
            cursor_at_end_blueprint(Path(args.rrd), layout)
            env = dict(os.environ, DISPLAY=f':{display}')
            result = subprocess.run(
                [str(rerun), '--bind', '127.0.0.1', '--port', str(free_port()),
                 '--screenshot-to', str(raw), '--window-size', args.window, args.rrd,
                 str(layout)],
                env=env, capture_output=True, text=True, timeout=180)
            if result.returncode != 0 or not raw.exists():
                print(result.stdout[-2000:] + result.stderr[-2000:], file=sys.stderr)
                return 1
            from PIL import Image
            img = Image.open(raw)
            if img.width > args.width:
                img = img.resize((args.width, round(img.height * args.width / img.width)),
                                 Image.LANCZOS)
            out = Path(args.output)
            out.parent.mkdir(parents=True, exist_ok=True)
            img.convert('RGB').save(out, optimize=True)
            print(f'replay_screenshot: {out} ({img.width}x{img.height})')
    finally:
        server.terminate()
        server.wait(timeout=10)
    return 0


if __name__ == '__main__':
    sys.exit(main())
