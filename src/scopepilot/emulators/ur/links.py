"""TCP plumbing shared by the emulator's servers: a listener per port and a delayed sender per client.

Every server binds its own loopback address on the controller's fixed port, so that
emulators run side by side (127.0.0.2, 127.0.0.3, …). :class:`Link` holds what the
fault injector acts on: whether the link is up and how late replies leave (slow replies).
A dropped link is a pulled cable, not a closed socket: nothing arrives either way (sent
data is lost, received data is ignored), the sockets stay open, and a client learns of it
only from the silence (the RTDE timestamp stops). Closing the sockets instead makes
ur-rtde reconnect from inside ``speedJ``, blocking the caller with the interpreter lock held.
"""

from __future__ import annotations

import queue
import socket
import threading
import time


class Link:
    """The network as the fault injector sees it: up or down, and the delay of every reply (s)."""

    def __init__(self) -> None:
        self.up = True
        self.reply_delay_s = 0.0
        self.clients: set = set()
        self.lock = threading.Lock()

    def drop(self) -> None:
        """Silence the link: until :meth:`restore`, nothing is delivered either way."""
        self.up = False

    def restore(self) -> None:
        self.up = True

    def close_all(self) -> None:
        """Close every client's socket (the emulator stops)."""
        with self.lock:
            clients = list(self.clients)
        for c in clients:
            c.close()


class Client:
    """One connected client: a socket, and a sender thread for what cannot leave at once.

    A message leaves from the caller's thread when the link has no delay and nothing is
    queued before it (a 500 Hz stream otherwise costs a thread hand-off per package, a
    quarter of a core on a small host, taken from the client's side of the test); a delayed
    reply, or the rest of a message the socket cannot take now (a client that stopped
    reading), goes to the sender thread, in order, so the controller's cycle never blocks.
    """

    def __init__(self, sock: socket.socket, link: Link, name: str) -> None:
        self.sock = sock
        self.link = link
        self.closed = threading.Event()
        self._out: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._pending = 0  # messages handed to the sender thread and not yet sent
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with link.lock:
            link.clients.add(self)
        self._sender = threading.Thread(target=self._send_loop, name=f"{name}-send", daemon=True)
        self._sender.start()

    def send(self, data: bytes) -> None:
        if self.closed.is_set() or not self.link.up:  # a dropped link loses what is sent
            return
        delay = self.link.reply_delay_s
        with self._lock:
            if delay <= 0 and self._pending == 0:
                try:
                    data = data[self.sock.send(data, socket.MSG_DONTWAIT):]
                except BlockingIOError:
                    pass
                except OSError:
                    self.close()
                    return
                if not data:
                    return
            self._pending += 1
            self._out.put((time.perf_counter() + delay, data))

    def _send_loop(self) -> None:
        while not self.closed.is_set():
            try:
                due, data = self._out.get(timeout=0.1)
            except queue.Empty:
                continue
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            try:
                self.sock.sendall(data)
            except OSError:
                self.close()
            with self._lock:
                self._pending -= 1

    def recv_exact(self, n: int) -> bytes | None:
        buf = b""
        while len(buf) < n:
            try:
                chunk = self.sock.recv(n - len(buf))
            except OSError:
                return None
            if not chunk:
                return None
            buf += chunk
        return buf

    def close(self) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        with self.link.lock:
            self.link.clients.discard(self)
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


class Listener:
    """Accept clients on ``(host, port)``; each runs ``serve(client)`` in its own thread."""

    def __init__(self, host: str, port: int, link: Link, serve, name: str) -> None:
        self.link, self.serve, self.name = link, serve, name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as err:
            self.sock.close()
            raise OSError(f"cannot bind {host}:{port} ({err.strerror}); another emulator or controller uses it, "
                          "or the address is not a loopback one (127.0.0.x)") from None
        self.sock.listen(8)
        self.sock.settimeout(0.1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept_loop, name=f"{name}-accept", daemon=True)
        self._thread.start()

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, _ = self.sock.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            sock.settimeout(None)
            client = Client(sock, self.link, self.name)
            threading.Thread(target=self._serve, args=(client,), name=f"{self.name}-client", daemon=True).start()

    def _serve(self, client: Client) -> None:
        try:
            self.serve(client)
        finally:
            client.close()

    def close(self) -> None:
        self._stop.set()
        self.sock.close()
        self._thread.join(timeout=1.0)


__all__ = ["Link", "Client", "Listener"]
