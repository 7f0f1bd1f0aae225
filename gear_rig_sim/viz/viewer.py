"""
Rerun viewers and servers on loopback, and a link to one that may come and go.

The SDK's own ``rr.spawn`` and ``rr.serve_grpc`` listen on all interfaces (0.0.0.0), so the
viewer processes here are the ``rerun`` CLI started with ``--bind`` (127.0.0.1 unless the user
asks for more) and with memory limits, each in its own process group so that stopping it stops
the real server too (the ``rerun`` Python wrapper can leave it running otherwise).

:class:`ViewerLink` keeps one recording stream connected to a gRPC URL: it probes the port,
notices a viewer that is gone (the port refuses, the process exited, or the SDK reports the
connection severed), says so once, and connects a fresh stream when the viewer is back.
Nothing here imports rclpy.
"""
from __future__ import annotations

import os
import signal
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090
#: the SDK's gRPC client and sink log every failed flush; the link reports a loss once instead
QUIET_RUST_LOG = 'warn,re_sdk=off,re_grpc_client=off'


def quiet_sdk_logging() -> None:
    """
    Silence the SDK's repeated connection errors (call it before ``import rerun``).

    Nothing changes if the user set ``RUST_LOG``.
    """
    os.environ.setdefault('RUST_LOG', QUIET_RUST_LOG)


def rerun_executable() -> str:
    here = Path(sys.executable).parent / 'rerun'
    return str(here) if here.exists() else (shutil.which('rerun') or 'rerun')


def grpc_url(host: str, port: int) -> str:
    if ':' in host:
        host = f'[{host}]'
    return f'rerun+http://{host}:{port}/proxy'


def url_address(url: str) -> tuple[str, int]:
    """(host, port) of a ``rerun+http://host:port/proxy`` URL; ValueError if it is not one."""
    u = urlparse(url)
    if u.scheme not in ('rerun', 'rerun+http', 'rerun+https') or not u.hostname:
        raise ValueError(f'{url!r} is not a rerun+http://HOST:PORT/proxy URL')
    return u.hostname, u.port or DEFAULT_GRPC_PORT


def port_open(host: str, port: int, timeout: float = 0.3) -> bool:
    """Whether something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def connect_host(bind: str) -> str:
    """Where a local client reaches a server bound to ``bind``."""
    if bind in ('0.0.0.0', ''):
        return '127.0.0.1'
    if bind == '::':
        return '::1'
    return bind


class ViewerProcess:
    """A ``rerun`` CLI process in its own process group."""

    def __init__(self, argv: list[str], log_path: str | None = None, what: str = 'viewer'):
        self.argv = argv
        self.what = what
        out = open(log_path, 'ab') if log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        if log_path:
            out.close()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_listening(self, host: str, port: int, timeout: float = 15.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.alive():
                return False
            if port_open(host, port, timeout=0.2):
                return True
            time.sleep(0.05)
        return False

    def stop(self, timeout: float = 5.0) -> None:
        """SIGTERM to the whole process group, SIGKILL if it does not go."""
        if self.proc.poll() is not None:
            self._reap_group()
            return
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=timeout)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            pass
        self._reap_group()

    def _reap_group(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass


def spawn_viewer(bind: str, port: int, memory_limit: str, server_memory_limit: str,
                 log_path: str | None = None) -> ViewerProcess:
    """Start the native viewer, its gRPC server on bind:port, with both memory limits."""
    return ViewerProcess([rerun_executable(), '--bind', bind, '--port', str(port),
                          '--memory-limit', memory_limit,
                          '--server-memory-limit', server_memory_limit,
                          '--hide-welcome-screen', '--expect-data-soon'], log_path, 'viewer')


def serve_web(bind: str, port: int, web_port: int, server_memory_limit: str,
              log_path: str | None = None) -> ViewerProcess:
    """Rerun's web viewer over HTTP on bind:web_port and its gRPC server on bind:port."""
    return ViewerProcess([rerun_executable(), '--serve-web', '--bind', bind, '--port', str(port),
                          '--web-viewer-port', str(web_port),
                          '--server-memory-limit', server_memory_limit], log_path, 'web viewer')


def severed(rec) -> str | None:
    """
    Return the SDK's complaint if the stream's gRPC connection is gone, else None.

    It waits at most 20 ms: a healthy stream that is still sending is not an error.
    """
    try:
        rec.flush(timeout_sec=0.02)
    except RuntimeError as exc:
        text = str(exc)
        if any(w in text for w in ('severed', 'disconnected', 'unable to connect')):
            return ' '.join(text.split())[:200]
    return None


class ViewerLink:
    """
    One gRPC viewer for a :class:`~gear_rig_sim.viz.rerun_map.Streams`, kept connected.

    ``make_stream(url)`` returns a new RecordingStream with a GrpcSink to ``url``; ``log(text)``
    reports. :meth:`check` (call it about once a second) returns ``'connected'`` when a stream was
    (re)attached, ``'lost'`` when the viewer went away or is not there, else None.
    """

    def __init__(self, url: str, streams, make_stream, log, process: ViewerProcess | None = None):
        self.url = url
        self.host, self.port = url_address(url)
        self.streams = streams
        self.make_stream = make_stream
        self.log = log
        self.process = process
        self.rec = None
        self.losses = 0
        self.ever_connected = False
        self._reported = False

    @property
    def connected(self) -> bool:
        return self.rec is not None

    def check(self) -> str | None:
        if self.rec is not None:
            why = None
            if self.process is not None and not self.process.alive():
                why = f'the {self.process.what} process exited ({self.process.proc.returncode})'
            elif not port_open(self.host, self.port):
                why = 'its port refuses connections'
            else:
                why = severed(self.rec)
            if why is None:
                return None
            self.streams.remove(self.rec)
            self.rec = None
            self.losses += 1
            self.log(f'viewer at {self.url} lost: {why}')
            self._reported = True
            return 'lost'
        up = port_open(self.host, self.port) and (self.process is None or self.process.alive())
        if not up:
            if not self._reported:
                self._reported = True
                self.log(f'no viewer at {self.url}')
                return 'lost'
            return None
        self.rec = self.make_stream(self.url)
        self.streams.add(self.rec)
        self.log(('viewer back' if self.ever_connected else 'streaming to viewer')
                 + f' at {self.url}')
        self.ever_connected = True
        self._reported = False
        return 'connected'

    def close(self, timeout: float = 2.0) -> None:
        if self.rec is not None:
            try:
                self.rec.flush(timeout_sec=timeout)
            except RuntimeError:
                pass
            self.streams.remove(self.rec)
            self.rec = None
