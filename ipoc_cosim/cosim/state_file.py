"""A file of the FMU states of a system's instances at one time (``simulate --save-state`` / ``--load-state``).

JSON: ``{"format": FORMAT, "time": t, "instances": {name: {"guid": ..., "fmi_version": ..., "state": base64}}}``,
the state being what the FMU's serialize function wrote (fmi2SerializeFMUstate / fmi3SerializeFMUState). On
load each instance of the system must be in the file with the same GUID (FMI 2.0) or instantiationToken
(FMI 3.0): the bytes of another build are never handed to an FMU.
"""
from __future__ import annotations

import base64
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from ..atomic import atomic_write_text
from ..errors import SystemSpecError

__all__ = ["FORMAT", "SavedStates", "write_states", "read_states"]

FORMAT = "ipoc_cosim FMU states 1"


@dataclass(frozen=True)
class SavedStates:
    """time (s) and, per instance name, (GUID or instantiation token, serialized state)."""

    time: float
    states: Mapping[str, tuple[str, bytes]]

    def check(self, names: Sequence[str], guids: Sequence[str], where: str) -> list[bytes]:
        """The states of instances ``names`` (in order); SystemSpecError naming a missing one or another build."""
        out = []
        for name, guid in zip(names, guids):
            if name not in self.states:
                raise SystemSpecError(f"{where} holds no state of instance {name!r} (it has "
                                      f"{', '.join(sorted(self.states)) or 'none'})")
            saved_guid, data = self.states[name]
            if saved_guid != guid:
                raise SystemSpecError(f"{where}: the state of instance {name!r} was saved by the FMU with GUID "
                                      f"{saved_guid}, this one's is {guid} (another build)")
            out.append(data)
        return out


def write_states(path: "str | os.PathLike[str]", time: float, states: Mapping[str, tuple[str, str, bytes]]) -> Path:
    """Write ``states`` (name -> (GUID, FMI version, bytes)) saved at ``time`` atomically to ``path``."""
    doc = {"format": FORMAT, "time": time,
           "instances": {name: {"guid": guid, "fmi_version": version, "state": base64.b64encode(data).decode()}
                         for name, (guid, version, data) in states.items()}}
    return atomic_write_text(path, json.dumps(doc, indent=1) + "\n")


def read_states(path: "str | os.PathLike[str]") -> SavedStates:
    """The states of the file ``path``; SystemSpecError (one line) if it is none of this format."""
    where = f"--load-state {path}"
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SystemSpecError(f"{where}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SystemSpecError(f"{where}: not a state file ({exc})") from None
    try:
        if doc["format"] != FORMAT:
            raise SystemSpecError(f"format {doc['format']!r}, expected {FORMAT!r}")
        time = float(doc["time"])
        states = {str(name): (str(entry["guid"]), base64.b64decode(entry["state"], validate=True))
                  for name, entry in doc["instances"].items()}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SystemSpecError(f"{where}: not a state file written by simulate --save-state ({exc})") from None
    return SavedStates(time, states)
