"""``python -m helpers.unit_sandbox ARGV...``: ``python -m wamrt ARGV...`` confined as a systemd unit confines
it, for tests/test_unit_sandbox.py. ``$WAMRT_TEST_SANDBOX`` (JSON, made by that test from the unit file):

- ``syscalls``: the names SystemCallFilter= allows; a seccomp filter lets only them through and kills the
  process (SIGSYS) on any other, as systemd does without SystemCallErrorNumber=;
- ``mdwe``: MemoryDenyWriteExecute=: no mapping both writable and executable, no mprotect to executable;
  such a call fails with EPERM, as under systemd (the learners see that and run without numba,
  wamrt/learning/jit.py);
- ``rlimits``: LimitRTPRIO=, LimitMEMLOCK= (``-1``: infinity);
- ``no_capabilities``: CapabilityBoundingSet= (empty): the bounding set is emptied, so after ``execve`` this
  root process has no capabilities, like the unit's non-root user (SCHED_FIFO only within RLIMIT_RTPRIO).
  Where this machine's hard limit is below the unit's and may not be raised (no CAP_SYS_RESOURCE: CI's
  RLIMIT_RTPRIO is 0, RLIMIT_MEMLOCK 8 MiB), the capability that stands in for the limit is kept instead:
  CAP_SYS_NICE for LimitRTPRIO=, CAP_IPC_LOCK for LimitMEMLOCK=;
- ``proc``: ProtectProc=invisible + ProcSubset=pid: a private mount namespace with /proc mounted again
  ``hidepid=invisible,subset=pid``.

NoNewPrivileges= comes with the seccomp filter. The rest of the unit (ProtectSystem=, IPAddressDeny=, ...)
is not reproduced here. Linux only; needs root (mount namespace, capability bounding set) and libseccomp.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import resource
import sys

CLONE_NEWNS = 0x00020000
MS_NOSUID, MS_NODEV, MS_NOEXEC, MS_REC, MS_PRIVATE = 0x2, 0x4, 0x8, 0x4000, 0x40000
PR_CAPBSET_DROP, PR_SET_NO_NEW_PRIVS = 24, 38
SCMP_ACT_KILL_PROCESS, SCMP_ACT_ALLOW = 0x80000000, 0x7FFF0000
SCMP_ACT_ERRNO_EPERM = 0x00050000 | errno.EPERM
SCMP_CMP_MASKED_EQ = 7
PROT_WRITE, PROT_EXEC, SHM_EXEC = 0x2, 0x4, 0o100000
CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23
STAND_INS = {"RLIMIT_RTPRIO": CAP_SYS_NICE, "RLIMIT_MEMLOCK": CAP_IPC_LOCK}


class ArgCmp(ctypes.Structure):  # struct scmp_arg_cmp
    _fields_ = [
        ("arg", ctypes.c_uint),
        ("op", ctypes.c_int),
        ("datum_a", ctypes.c_uint64),
        ("datum_b", ctypes.c_uint64),
    ]


def _check(rc: int, what: str) -> None:
    if rc != 0:
        code = ctypes.get_errno() or -rc
        raise SystemExit(f"unit_sandbox: {what} failed: {os.strerror(code)}")


def private_proc(libc: ctypes.CDLL) -> None:
    _check(libc.unshare(CLONE_NEWNS), "unshare(CLONE_NEWNS)")
    _check(libc.mount(None, b"/", None, MS_REC | MS_PRIVATE, None), "making / private")
    opts = b"hidepid=invisible,subset=pid"
    _check(libc.mount(b"proc", b"/proc", b"proc", MS_NOSUID | MS_NODEV | MS_NOEXEC, opts), "mounting /proc")


def set_limits(rlimits: dict[str, int]) -> set[int]:
    """Set the unit's resource limits; the capabilities to keep for those this machine cannot grant."""
    keep: set[int] = set()
    for name, value in rlimits.items():
        which = getattr(resource, name)
        limit = resource.RLIM_INFINITY if value == -1 else value
        _, hard = resource.getrlimit(which)
        if hard != resource.RLIM_INFINITY and (limit == resource.RLIM_INFINITY or limit > hard):
            keep.add(STAND_INS[name])
            continue
        resource.setrlimit(which, (limit, limit))
    return keep


def drop_capabilities(libc: ctypes.CDLL, keep: set[int]) -> None:
    for cap in range(64):
        if cap in keep:
            continue
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            if ctypes.get_errno() == errno.EINVAL:  # past the last capability this kernel knows
                return
            _check(-1, f"dropping capability {cap}")


def seccomp(names: list[str], mdwe: bool) -> None:
    sc = ctypes.CDLL("libseccomp.so.2", use_errno=True)
    sc.seccomp_init.restype = ctypes.c_void_p
    sc.seccomp_init.argtypes = [ctypes.c_uint32]
    sc.seccomp_syscall_resolve_name.argtypes = [ctypes.c_char_p]
    sc.seccomp_rule_add_array.argtypes = [
        ctypes.c_void_p,
        ctypes.c_uint32,
        ctypes.c_int,
        ctypes.c_uint,
        ctypes.POINTER(ArgCmp),
    ]
    sc.seccomp_load.argtypes = [ctypes.c_void_p]
    ctx = sc.seccomp_init(SCMP_ACT_KILL_PROCESS)

    def rule(action: int, nr: int, *conditions: tuple[int, int, int]) -> None:
        cmps = (ArgCmp * max(1, len(conditions)))(*[ArgCmp(a, SCMP_CMP_MASKED_EQ, m, v) for a, m, v in conditions])
        _check(sc.seccomp_rule_add_array(ctx, action, nr, len(conditions), cmps), f"a rule for {nr}")

    # MemoryDenyWriteExecute=: allowed without the forbidden bits (argument & mask == 0), refused with EPERM
    # with them, as systemd does (its filter answers EPERM there; only SystemCallFilter= kills).
    guarded = {"mmap": [PROT_WRITE, PROT_EXEC], "mprotect": [PROT_EXEC]}
    guarded |= {"pkey_mprotect": [PROT_EXEC], "shmat": [SHM_EXEC]}
    for name in sorted(set(names)):
        nr = sc.seccomp_syscall_resolve_name(name.encode())
        if nr < 0:  # not a system call on this architecture
            continue
        if mdwe and name in guarded:
            bits = guarded[name]
            for bit in bits:  # each rule alone: allowed if any one forbidden bit is clear
                rule(SCMP_ACT_ALLOW, nr, (2, bit, 0))
            every = sum(bits)
            rule(SCMP_ACT_ERRNO_EPERM, nr, (2, every, every))  # all of them set: EPERM
        else:
            rule(SCMP_ACT_ALLOW, nr)
    _check(sc.seccomp_load(ctx), "loading the seccomp filter")


def main() -> None:
    spec = json.loads(os.environ.pop("WAMRT_TEST_SANDBOX"))
    libc = ctypes.CDLL(None, use_errno=True)
    if spec.get("proc"):
        private_proc(libc)
    keep = set_limits(spec.get("rlimits", {}))
    if spec.get("no_capabilities"):
        drop_capabilities(libc, keep)
    _check(libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "PR_SET_NO_NEW_PRIVS")
    if spec.get("syscalls") is not None:
        seccomp(spec["syscalls"], bool(spec.get("mdwe")))
    os.execv(sys.executable, [sys.executable, "-m", "wamrt", *sys.argv[1:]])


if __name__ == "__main__":
    main()
