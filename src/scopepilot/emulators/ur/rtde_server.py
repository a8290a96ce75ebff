"""The RTDE server (port 30004): version negotiation, recipes, start/pause, data packages both ways.

Each client gets its own recipes. Output recipe: the variables it names, sent every
``controller rate / frequency`` periods once started (a frequency above the controller's
is the controller's). Input recipes are numbered from 1 per client in the order set up
(ur-rtde's ``RECIPE_n`` constants rely on it); an input another client already writes is
answered ``IN_USE``. A data package from the client writes its recipe's inputs into the
controller (:meth:`URController.write_inputs`).
"""

from __future__ import annotations

import struct
import threading

from scopepilot.emulators.ur import rtde_codec as rc
from scopepilot.emulators.ur.links import Client


class _OutputRecipe:
    """A client's output recipe, resolved once at set-up into what each field reads.

    At 500 Hz for each of ur-rtde's two clients, looking up every name (dozens of
    registers) each period cost the emulator a fifth of a core, which a shared test host
    takes from perception; resolved, a package is one pass over the fields.
    """

    def __init__(self, names: list[str], types: list[str], registers, sampled: set[str]) -> None:
        self._struct = rc.recipe_struct(types)
        self._fields = []  # (source, key, vector?): 0 a sampled output, 1 a register (list, index), 2 constants
        for name, t in zip(names, types):
            register = rc.register_type(name)
            if name in sampled:
                self._fields.append((0, name, t.startswith("VECTOR")))
            elif register is not None and register != "BOOL":
                kind, index = name.rsplit("_register_", 1)
                self._fields.append((1, (getattr(registers, kind), int(index)), False))
            else:  # a bit register, or an output the emulator does not model: zeros
                self._fields.append((2, [False] if register == "BOOL" else [0] * rc.value_count(t), True))

    def pack(self, sample: dict) -> bytes:
        flat = []
        for source, key, vector in self._fields:
            if source == 0:
                value = sample[key]
                flat.extend(value) if vector else flat.append(value)
            elif source == 1:
                flat.append(key[0][key[1]])
            else:
                flat.extend(key)
        return self._struct.pack(*flat)


class _Session:
    def __init__(self, client: Client) -> None:
        self.client = client
        self.protocol = 1
        self.outputs: _OutputRecipe | None = None
        self.every = 1  # send outputs every n controller periods
        self.inputs: dict[int, tuple[list[str], list[str]]] = {}
        self.started = False


#: the register ur-rtde's control script reads its command from
COMMAND_REGISTER = "input_int_register_0"


class RTDEServer:
    """Serve RTDE for ``controller`` (see the module docstring); :meth:`serve` runs one client."""

    def __init__(self, controller) -> None:
        self.c = controller
        self._sessions: set[_Session] = set()
        self._lock = threading.Lock()
        self._input_owner: dict[str, _Session] = {}
        #: command packages still to lose (fault ``lose_commands``): read by no controller cycle
        self.lose_commands = 0
        controller.add_listener(self._on_step)

    # -------------------------------------------------------------- streaming
    def _on_step(self, step: int) -> None:
        with self._lock:
            sessions = [s for s in self._sessions if s.started and s.outputs is not None]
        if not sessions:
            return
        sample = self.c.sample()
        for s in sessions:
            if step % s.every:
                continue
            try:
                payload = bytes([1]) + s.outputs.pack(sample)
            except struct.error:
                continue
            s.client.send(rc.pack_package(rc.DATA_PACKAGE, payload))

    # -------------------------------------------------------------- one client
    def serve(self, client: Client) -> None:
        s = _Session(client)
        with self._lock:
            self._sessions.add(s)
        try:
            while True:
                head = client.recv_exact(rc.HEADER.size)
                if head is None:
                    return
                size, kind = rc.HEADER.unpack(head)
                payload = client.recv_exact(size - rc.HEADER.size) if size > rc.HEADER.size else b""
                if payload is None:
                    return
                if client.link.up:  # a dropped link: what the client sends never arrives
                    self._handle(s, kind, payload)
        finally:
            with self._lock:
                self._sessions.discard(s)
                for name in [n for n, owner in self._input_owner.items() if owner is s]:
                    del self._input_owner[name]

    def _handle(self, s: _Session, kind: int, payload: bytes) -> None:
        send = s.client.send
        if kind == rc.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack(">H", payload[:2])
            ok = version in (1, 2)
            if ok:
                s.protocol = version
            send(rc.pack_package(kind, bytes([ok])))
        elif kind == rc.GET_URCONTROL_VERSION:
            send(rc.pack_package(kind, struct.pack(">IIII", *self.c.version)))
        elif kind == rc.SETUP_OUTPUTS:
            frequency = self.c.rate_hz
            if s.protocol >= 2:
                (frequency,) = struct.unpack(">d", payload[:8])
                payload = payload[8:]
            names = [n for n in payload.decode().split(",") if n]
            types = [rc.variable_type(n) for n in names]
            if "NOT_FOUND" in types:
                s.outputs = None
                send(rc.pack_package(kind, bytes([0]) + ",".join(types).encode()))
                return
            s.outputs = _OutputRecipe(names, types, self.c.registers, set(self.c.sample()))
            s.every = max(1, round(self.c.rate_hz / frequency)) if frequency > 0 else 1
            send(rc.pack_package(kind, bytes([1]) + ",".join(types).encode()))
        elif kind == rc.SETUP_INPUTS:
            names = [n for n in payload.decode().split(",") if n]
            with self._lock:
                types = []
                for n in names:
                    owner = self._input_owner.get(n)
                    types.append("IN_USE" if owner is not None and owner is not s else rc.variable_type(n, inputs=True))
                ok = not any(t in ("IN_USE", "NOT_FOUND") for t in types)
                recipe = len(s.inputs) + 1 if ok else 0
                if ok:
                    s.inputs[recipe] = (names, types)
                    for n in names:
                        self._input_owner[n] = s
            send(rc.pack_package(kind, bytes([recipe]) + ",".join(types).encode()))
        elif kind == rc.START:
            s.started = s.outputs is not None or bool(s.inputs)
            send(rc.pack_package(kind, bytes([s.started])))
        elif kind == rc.PAUSE:
            s.started = False
            send(rc.pack_package(kind, bytes([1])))
        elif kind == rc.DATA_PACKAGE:
            recipe = payload[0]
            if recipe not in s.inputs or not s.started:
                return  # the controller ignores a package for no recipe
            names, types = s.inputs[recipe]
            try:
                values = rc.unpack_values(types, payload[1:])
            except struct.error:
                send(rc.text_message(f"data package for recipe {recipe} has the wrong size", level=2))
                return
            if self.lose_commands > 0 and COMMAND_REGISTER in names:
                self.lose_commands -= 1  # overwritten by the next package before a cycle read it
                return
            self.c.write_inputs(names, values)


__all__ = ["RTDEServer"]
