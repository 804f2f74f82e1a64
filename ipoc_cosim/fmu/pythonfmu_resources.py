"""The resources of a pythonfmu FMU built here (``resources/slavemodule.txt``): the slave module and the class
line pythonfmu's C++ loader looks for, the bundled kernel package and support module, each named by the hash of
its content (:mod:`.bundling`)."""
from __future__ import annotations

import hashlib
import re
from typing import Mapping

from .bundling import KERNEL_FILES, KERNEL_PREFIX, SUPPORT_PREFIX, kernel_digest

__all__ = ["pythonfmu_resource_problems"]

_CLASS_LINE = re.compile(r"^class (\w+)\(\s*Fmi2Slave\s*\)\s*:", re.M)  # what pythonfmu's C++ loader looks for


def pythonfmu_resource_problems(model_identifier: str, files: Mapping[str, bytes]) -> list[str]:
    """resources/: the slave module and its class line, the kernel package and the support module, each named
    by the hash of its content (the slave module as ``_fmu_<model>_<8 hex>``)."""
    problems: list[str] = []
    module = files.get("resources/slavemodule.txt", b"").decode().strip()
    script = files.get(f"resources/{module}.py")
    if not module or script is None:
        return ["resources/slavemodule.txt does not name a slave module in resources/"]
    if module != f"_fmu_{model_identifier.lower()}_{hashlib.sha256(script).hexdigest()[:8]}":
        # pythonfmu imports a slave module once per process, by name: the name must change with the content
        problems.append(f"the slave module {module} does not match the hash of its content")
    text = script.decode("utf-8")
    m = _CLASS_LINE.search(text)
    if m is None or m.group(1) != model_identifier:
        problems.append(f"the slave module's first Fmi2Slave class is {m.group(1) if m else None!r}, "
                        f"expected {model_identifier!r}")
    km = re.search(rf"^KERNELS = '({KERNEL_PREFIX}[0-9a-f]{{8}})'$", text, re.M)
    if km is None:
        problems.append("the slave module does not name a bundled kernel package")
    else:
        pkg = km.group(1)
        kernel_files = {n: files.get(f"resources/{pkg}/{n}") for n in KERNEL_FILES}
        absent = [n for n, data in kernel_files.items() if data is None]
        if absent:
            problems.append(f"resources/{pkg}/{absent[0]} is missing")
        elif KERNEL_PREFIX + kernel_digest(kernel_files) != pkg:  # type: ignore[arg-type]
            problems.append(f"the kernel package {pkg} does not match the hash of its content")
        if f"resources/{pkg}/__init__.py" not in files:
            problems.append(f"resources/{pkg}/__init__.py is missing")
    sm = re.search(rf"^SUPPORT = '({SUPPORT_PREFIX}[0-9a-f]{{8}})'$", text, re.M)
    if sm is None:
        problems.append("the slave module does not name a bundled support module")
    else:
        data = files.get(f"resources/{sm.group(1)}.py")
        if data is None:
            problems.append(f"resources/{sm.group(1)}.py is missing")
        elif f"{SUPPORT_PREFIX}{hashlib.sha256(data).hexdigest()[:8]}" != sm.group(1):
            problems.append(f"the support module {sm.group(1)} does not match the hash of its content")
    return problems
