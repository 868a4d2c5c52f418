"""MAVLink connection strings -> pymavlink connections (MAVLink 2 parser, robust parsing).

Accepted forms (the pymavlink / MAVROS ``fcu_url`` spellings):

* ``udpin:HOST:PORT``  listen on HOST only (PX4 SITL's onboard link on this computer: ``udpin:127.0.0.1:14540``;
                       0.0.0.0 listens on every interface, see ``listens_on_every_interface``); replies go to the last sender;
* ``udpout:HOST:PORT`` send to HOST:PORT (the autopilot learns our address from our heartbeat);
* ``udp:HOST:PORT``    the same as udpin (pymavlink's legacy spelling);
* ``tcp:HOST:PORT``    connect (ArduPilot SITL: ``tcp:127.0.0.1:5760``); ``tcpin:HOST:PORT`` listen;
* a serial device: ``/dev/ttyACM0`` (baud from the separate baud argument), ``/dev/ttyUSB0:921600``,
  ``/dev/ttyUSB0,921600`` or ``serial:/dev/ttyUSB0:921600``.
"""
from __future__ import annotations

import os
import re
import socket
from dataclasses import dataclass
from typing import Any

# pymavlink picks its process-wide protocol when mavutil is first imported: ask for MAVLink 2 as the gripper
# backend does, so that the import order of the two never matters. (Our connections get a parser of their own.)
os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # after the protocol choice
from pymavlink.dialects.v20 import all as mavlink2

_HOST_PORT = re.compile(r'^[A-Za-z0-9_.\-]+:(\d{1,5})$')
_NET_PREFIXES = ('udpin:', 'udpout:', 'udp:', 'tcp:', 'tcpin:')
#: Receive buffer asked for UDP sockets. Each small datagram costs the kernel ~1 KiB of buffer, so Linux's
#: default (212992 B) holds only ~200 MAVLink frames: a 50 ms scheduling hiccup at 4 kHz overflows it. The kernel
#: caps the request at net.core.rmem_max.
UDP_RCVBUF_BYTES = 4 << 20


@dataclass(frozen=True)
class ConnectionSpec:
    """A validated connection: ``device`` is what pymavlink's mavlink_connection takes."""

    kind: str  # 'udpin' | 'udpout' | 'tcp' | 'tcpin' | 'serial'
    device: str
    baud: int

    def describe(self) -> str:
        """Human-readable form for logs and diagnostics."""
        return f'{self.device}@{self.baud}' if self.kind == 'serial' else self.device

    @property
    def listens_on_every_interface(self) -> bool:
        """True for a listening socket bound to the wildcard address (0.0.0.0, ::, or an empty host)."""
        if self.kind not in ('udpin', 'tcpin'):
            return False
        host = self.device.split(':', 1)[1].rsplit(':', 1)[0].strip('[]')
        return host in ('', '0.0.0.0', '::')


def parse_connection(connection: str, baud: int = 921600) -> ConnectionSpec:
    """Validate a connection string (see the module doc); raise ValueError with the reason when it is wrong."""
    text = connection.strip()
    if not text:
        raise ValueError('empty MAVLink connection string')
    for prefix in _NET_PREFIXES:
        if text.startswith(prefix):
            rest = text[len(prefix):]
            match = _HOST_PORT.match(rest)
            if not match or not 0 < int(match.group(1)) < 65536:
                raise ValueError(f'{connection!r}: expected {prefix}HOST:PORT with a port in 1..65535')
            kind = 'udpin' if prefix in ('udpin:', 'udp:') else prefix[:-1]
            return ConnectionSpec(kind, ('udpin:' + rest) if kind == 'udpin' else text, int(baud))
    if text.startswith('serial:'):
        text = text[len('serial:'):]
    if text.startswith('/dev/') or re.match(r'^COM\d+', text, re.IGNORECASE):
        device, serial_baud = text, int(baud)
        match = re.match(r'^(.*?)[:,](\d+)$', text)
        if match:
            device, serial_baud = match.group(1), int(match.group(2))
        if serial_baud <= 0:
            raise ValueError(f'{connection!r}: baud must be > 0')
        return ConnectionSpec('serial', device, serial_baud)
    raise ValueError(f'{connection!r}: not a MAVLink connection (udpin:, udpout:, tcp:, tcpin:, or a serial device)')


def open_connection(spec: ConnectionSpec, source_system: int, source_component: int) -> Any:
    """Open the connection; returns a pymavlink ``mavfile``. Raises OSError/serial errors when it cannot.

    The connection gets its own MAVLink 2 parser of the ``all`` dialect (common + ardupilotmega + ...),
    so it decodes both protocol versions and never depends on (or changes) pymavlink's process-wide
    dialect and MAVLINK20 settings, which other modules may have chosen.
    """
    if spec.kind == 'serial':
        conn = mavutil.mavlink_connection(spec.device, baud=spec.baud, source_system=source_system,
                                          source_component=source_component, autoreconnect=False)
    elif spec.kind == 'tcp':
        # One attempt: the bridge's supervisor owns retrying, never a blocking sleep loop in pymavlink.
        conn = mavutil.mavlink_connection(spec.device, source_system=source_system,
                                          source_component=source_component, retries=0, autoreconnect=False)
    else:
        conn = mavutil.mavlink_connection(spec.device, source_system=source_system,
                                          source_component=source_component)
    if spec.kind in ('udpin', 'udpout'):
        try:
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
        except OSError:
            pass  # keep the default buffer; only burst tolerance suffers
    conn.mav = mavlink2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = '2.0'
    conn.first_byte = False  # no auto-switch: it would flip pymavlink's global dialect
    return conn
