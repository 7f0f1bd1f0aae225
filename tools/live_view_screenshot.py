"""
A real screenshot of the Rerun viewer fed live by live_view (the README's "Watch it live").

    python tools/live_view_screenshot.py [-o docs/images/live_view.png] [--seconds 12]

Starts a private Xvfb display, the native viewer on it (``rerun --bind 127.0.0.1``, Mesa's
software renderer), the installed ``sim_node`` (CB, driver excitation) and ``live_view
--connect`` on a ROS domain of its own, changes ``mesh_frequency`` and then ``clutch_config``
while it runs (as ``ros2 param set`` would), and grabs the screen with ImageMagick's
``import``. Needs Xvfb, Mesa and ImageMagick (Debian: ``apt-get install xvfb
mesa-vulkan-drivers libgl1-mesa-dri imagemagick``) and the Makefile's environment.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'tools'))
from replay_screenshot import free_display, free_port  # noqa: E402


def executable(name):
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / name)


def start(argv, env, log):
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop(p):
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    p.wait()


def set_params(domain, pairs, wait_s):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node('screenshot_params', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    client = AsyncParameterClient(node, 'sim_node')
    try:
        end = time.monotonic() + 30
        while not client.services_are_ready() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        for name, value in pairs:
            fut = client.set_parameters([Parameter(name, value=value)])
            ex.spin_until_future_complete(fut, timeout_sec=10)
            time.sleep(wait_s)
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('-o', '--output', default=str(REPO / 'docs' / 'images' / 'live_view.png'))
    ap.add_argument('--window', default='1400x900')
    ap.add_argument('--width', type=int, default=1400)
    ap.add_argument('--seconds', type=float, default=4.0, help='wall time between changes')
    args = ap.parse_args(argv)
    if not shutil.which('Xvfb'):
        print('live_view_screenshot: Xvfb not found (apt-get install xvfb '
              'mesa-vulkan-drivers libgl1-mesa-dri)', file=sys.stderr)
        return 2
    from gear_rig_sim.common.ros_domain import claim_domain_id, isolated_env
    domain, _lock = claim_domain_id()
    display = free_display()
    port = free_port()
    w, h = args.window.split('x')
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        log = open(Path(tmp) / 'procs.log', 'wb')
        env = dict(isolated_env(domain), DISPLAY=f':{display}')
        try:
            procs.append(start(['Xvfb', f':{display}', '-screen', '0', f'{w}x{h}x24',
                                '-nolisten', 'tcp'], env, log))
            time.sleep(1.0)
            rerun = str(Path(sys.executable).parent / 'rerun')
            procs.append(start([rerun, '--bind', '127.0.0.1', '--port', str(port),
                                '--window-size', args.window, '--hide-welcome-screen',
                                '--memory-limit', '1GiB'], env, log))
            time.sleep(4.0)
            procs.append(start([executable('sim_node'), '--ros-args', '-p',
                                'clutch_config:=CB', '-p', 'excitation:=driver',
                                '-p', 'excitation_amplitude:=2.0e-05'], env, log))
            procs.append(start([executable('live_view'), '--connect',
                                f'rerun+http://127.0.0.1:{port}/proxy'], env, log))
            time.sleep(args.seconds)
            set_params(domain, [('mesh_frequency', 2200.0), ('mesh_frequency', 1600.0),
                                ('clutch_config', 'CI')], args.seconds)
            raw = Path(tmp) / 'shot.png'
            # the viewer paints it itself (a grab of the X root is black with Vulkan on Xvfb)
            from rerun.experimental import ViewerClient
            ViewerClient.connect(f'rerun+http://127.0.0.1:{port}/proxy').save_screenshot(
                str(raw))
            from PIL import Image
            img = Image.open(raw)
            if img.width > args.width:
                img = img.resize((args.width, round(img.height * args.width / img.width)),
                                 Image.LANCZOS)
            out = Path(args.output)
            out.parent.mkdir(parents=True, exist_ok=True)
            img.convert('RGB').save(out, optimize=True)
            print(f'live_view_screenshot: {out} ({img.width}x{img.height})')
        finally:
            for p in reversed(procs):
                stop(p)
            log.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
