"""LLVM IR as text, without what numba numbers from process-wide counters: two compiles of
the same code compare equal."""

from __future__ import annotations

import re


def without_names(llvm: str) -> str:
    """LLVM IR without what numba numbers from process-wide counters: mangled function names
    (a per-dispatcher id, and the string constants that hold them), the numbers in block labels
    and value names (its counters of blocks and variables), so that what is left is the
    instructions, their operands' roles and the constants."""
    llvm = re.sub(r"\s*;.*$|^source_filename = .*$", "", llvm, flags=re.M)  # comments too
    llvm = re.sub(r"_ZN[0-9A-Za-z_$]+", "<name>", llvm)
    llvm = re.sub(r"\[\d+ x i8\] c\"missing Environment", "[n x i8] c\"missing Environment", llvm)
    llvm = re.sub(r"\bB\d+", "B#", llvm)  # block labels
    # value names: numbers from numba's counters, and as many version suffixes as renames
    return re.sub(r"[%@][\w.$\"-]+", lambda name: re.sub(r"(\.?\d+)+", "#", name.group()), llvm)
