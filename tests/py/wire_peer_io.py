"""Shared byte sources for the wire interop peers: a UDP socket on loopback or a serial/pty device.

Only loopback addresses are ever bound. Prints "READY <port>" (UDP) or "READY" (serial) on stdout
once it listens, so the Rust test knows when to start sending.
"""
import os
import select
import socket
import sys
import time


class Source:
    """Yields chunks of bytes: one datagram per chunk (UDP) or whatever read() returned (serial)."""

    def __init__(self, args):
        self.udp = args.udp
        if args.udp:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind(("127.0.0.1", 0))
            self.fd = self.sock.fileno()
            print("READY", self.sock.getsockname()[1], flush=True)
        else:
            self.fd = os.open(args.serial, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
            print("READY", flush=True)

    def chunks(self, deadline):
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.fd], [], [], 0.05)
            if not r:
                yield None
                continue
            try:
                if self.udp:
                    data = self.sock.recv(65536)
                else:
                    data = os.read(self.fd, 65536)
            except BlockingIOError:
                continue
            if not data and not self.udp:
                time.sleep(0.01)
                continue
            yield data


def add_args(parser):
    g = parser.add_mutually_exclusive_group(required=True)
    g.add_argument("--udp", action="store_true", help="listen on 127.0.0.1, ephemeral port")
    g.add_argument("--serial", help="read this device (a pty made by socat)")
    parser.add_argument("--count", type=int, required=True, help="messages to wait for")
    parser.add_argument("--timeout", type=float, default=20.0, help="give up after this many seconds")


def jsonable(v):
    """NaN/inf as strings (JSON has no NaN), bytes as lists, recursively."""
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return str(v)
        return v
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    return v


def log(*a):
    print(*a, file=sys.stderr, flush=True)
