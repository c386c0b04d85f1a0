"""The meshcat server of :class:`~bipedopt.viz.meshcat_player.MeshcatPlayer`, bound to one host.

meshcat 0.3's server (``meshcat.servers.zmqserver``) binds its ZeroMQ socket to
127.0.0.1 but lets tornado's web server listen on every interface (``app.listen(port)``
with no address), and its command line has no host option. This module runs the same
server with the web server bound to ``--host`` only (default 127.0.0.1) and the ZeroMQ
socket, which only the starting process talks to, on 127.0.0.1 always.

It runs as a subprocess (``python -m bipedopt.viz.meshcat_server``, started by
:func:`start_server`), prints ``zmq_url=`` and ``web_url=`` lines as meshcat's does, and
stops when the process that started it is gone (its parent pid is checked every
:data:`PARENT_CHECK` seconds): no server outlives the player that started it, even one
killed by SIGKILL.
"""

from __future__ import annotations

import argparse
import atexit
import os
import subprocess
import sys
import tempfile
import warnings

import tornado.ioloop
import tornado.web

with warnings.catch_warnings():  # meshcat 0.3 imports zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    from meshcat.servers import zmqserver

PARENT_CHECK = 1.0
"""Seconds between two checks that the starting process is still alive."""

LOOPBACK = ("127.0.0.1", "localhost", "::1")
"""Hosts that only this machine can reach."""


def is_loopback(host: str) -> bool:
    """Whether a server on ``host`` is reachable from this machine only."""
    import ipaddress

    if host in LOOPBACK:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # (a host name other than localhost: it may resolve anywhere)
        return False


def url_host(host: str) -> str:
    """``host`` as it is written in a URL (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host else host


def start_server(host: str = "127.0.0.1", port: int | None = None
                 ) -> tuple[subprocess.Popen, str, str]:
    """Start the server as a subprocess; return it, its ZeroMQ URL and its web URL.

    The subprocess is in its own session (a Ctrl-C in the terminal reaches the player,
    which stops it, not the server directly), and it is killed when Python exits.

    Args:
        host: the address the web server listens on.
        port: its port (default: the first free one from 7000).

    Raises:
        RuntimeError: the server exited before it printed its URLs (the message
            carries what it printed on stderr: a port in use, an unknown host).
    """
    args = [sys.executable, "-u", "-m", "bipedopt.viz.meshcat_server", "--host", host,
            "--parent", str(os.getpid())]
    if port is not None:
        args += ["--port", str(port)]
    err = tempfile.TemporaryFile()  # (a pipe nobody reads would fill up and block it)
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, start_new_session=True)
    urls = {}
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if not line and proc.poll() is not None:
            err.seek(0)
            said = [s for s in err.read().decode("utf-8", "replace").splitlines() if s.strip()]
            raise RuntimeError(f"the server exited with code {proc.returncode}"
                               + (f": {said[-1].strip()}" if said else ""))
        key, _, value = line.partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    atexit.register(stop_server, proc)
    return proc, urls["zmq_url"], urls["web_url"]


def stop_server(proc: subprocess.Popen) -> None:
    """Kill the server ``proc`` and reap it (idempotent)."""
    if proc.poll() is None:
        proc.kill()
    proc.wait()


class _ParentWatch:
    """Stops the server's loop when its parent process is no longer the one that started it."""

    def __init__(self, parent: int, loop):
        self.parent, self.loop = parent, loop

    def check(self) -> None:
        if os.getppid() != self.parent:
            self.loop.stop()


class HostApplication(tornado.web.Application):
    """A tornado application that listens on one address only (``host``)."""

    def __init__(self, handlers, host: str):
        super().__init__(handlers)
        self.host = host

    def listen(self, port, address=None, **kwargs):
        """Listen on ``port`` of :attr:`host` (``address`` is ignored: the host decides)."""
        return super().listen(port, address=self.host, **kwargs)


class HostBridge(zmqserver.ZMQWebSocketBridge):
    """meshcat's ZeroMQ-websocket bridge with its web server on ``web_host`` only.

    meshcat's bridge uses its ``host`` (here always 127.0.0.1) for the ZeroMQ socket
    and the web URL, and listens on every interface; this one serves the same files and
    websocket through a :class:`HostApplication`.
    """

    def __init__(self, web_host: str, port: int | None):
        self.web_host = web_host  # (read by make_app, which the base __init__ calls)
        super().__init__(host="127.0.0.1", port=port)
        self.web_url = f"http://{url_host(web_host)}:{self.fileserver_port}/static/"

    def make_app(self):
        """The routes of meshcat's app (viewer files, websocket), served on :attr:`web_host`."""
        return HostApplication([
            (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
             {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
            (r"/", zmqserver.WebSocketHandler, {"bridge": self})], self.web_host)


def main(argv=None) -> None:
    """Run the server until the parent process is gone (or it is killed)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument("--parent", type=int, default=os.getppid())
    args = parser.parse_args(argv)
    bridge = HostBridge(args.host, args.port)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}", flush=True)
    watch = _ParentWatch(args.parent, bridge.ioloop)
    tornado.ioloop.PeriodicCallback(watch.check, PARENT_CHECK * 1000).start()
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
