"""The host's exceptions: each kind of failure has its own exit code and a hint on what to do.

``nf-host`` catches :class:`NfError`, prints ``error: <message>`` and ``hint: <hint>`` and exits
with ``exit_code``; ``docs/exit-codes.md`` lists the codes. Anything else that escapes is a bug
(exit code 1).
"""

__all__ = ["NfError", "UsageError", "NoBoard", "PermissionDenied", "ProtocolMismatch",
           "CommandRejected", "GatewareMismatch", "LinkLost", "LinkTimeout", "DeviceFault",
           "BiasFault", "PlatformFault", "HomingFailed", "EStop", "RecordLoss", "DataFileError",
           "FindFailed", "AccumulatorMismatch",
           "EXIT_OK", "EXIT_INTERNAL", "exit_codes", "UDEV_RULE_PATH"]

#: Success.
EXIT_OK = 0
#: An unexpected exception (a bug): not an NfError.
EXIT_INTERNAL = 1
#: The udev rule shipped with the host, relative to the repository / installed package.
UDEV_RULE_PATH = "host/udev/60-north-finder.rules"


class NfError(Exception):
    """Base of the host's errors (raised as such: an internal error).

    ``exit_code`` is the process exit status for this kind of failure, ``hint`` says what the
    user can do about it (class default, or given per error)."""
    exit_code = EXIT_INTERNAL
    hint = ""

    def __init__(self, message="", *, hint=None):
        super().__init__(message)
        if hint is not None:
            self.hint = hint

    def __str__(self):
        return super().__str__() or type(self).__doc__.strip().splitlines()[0]


class UsageError(NfError):
    """Bad command line or arguments."""
    exit_code = 2
    hint = "see nf-host --help"


class NoBoard(NfError):
    """No board found."""
    exit_code = 3
    hint = ("connect the board by USB and check that it is powered and programmed with the "
            "instrument bitstream; give its URL with --device (ftdi://..., socket://host:port or a "
            "serial device path), or run with --sim")


class PermissionDenied(NfError):
    """No permission to open the board's USB device."""
    exit_code = 4
    hint = (f"install the shipped udev rule and re-plug the board: sudo cp {UDEV_RULE_PATH} "
            "/etc/udev/rules.d/ && sudo udevadm control --reload-rules && sudo udevadm trigger "
            "(and add yourself to the plugdev group: sudo usermod -aG plugdev $USER, then log in "
            "again)")


class ProtocolMismatch(NfError):
    """The board speaks another version of the host-board protocol."""
    exit_code = 5
    hint = "load a bitstream built from the same version as this host, or update the host"


class CommandRejected(ProtocolMismatch):
    """The board rejected a command (an ERROR response to a READ, WRITE or STREAM).

    Host and board disagree on the protocol or the register map."""


class GatewareMismatch(NfError):
    """The board's gateware is not the one this host expects (magic, version or build hash)."""
    exit_code = 6
    hint = "load the matching bitstream (make bitstream VARIANT=instrument) or drop the build-hash check"


class LinkLost(NfError):
    """The link to the board was lost."""
    exit_code = 7
    hint = "check the USB cable and the board's power; unplug and re-plug, then run again"


class LinkTimeout(LinkLost):
    """The board did not answer in time (every request is resent with its tag first)."""
    hint = ("check that the board runs the instrument bitstream at the expected baud rate and "
            "that no other program uses the port")


class DeviceFault(NfError):
    """The board reported a fault.

    ``status`` holds the FaultBit bits (or 0 if unknown)."""
    exit_code = 8
    hint = "check the e-stop, the motor drives and the wiring; clear the fault and run again"

    def __init__(self, message="", *, status=0, hint=None):
        super().__init__(message, hint=hint)
        self.status = status


class BiasFault(DeviceFault):
    """The bias table faulted (mark timeout, e-stop or drive fault)."""


class PlatformFault(DeviceFault):
    """The platform faulted (move timeout, encoder not following, e-stop or drive fault)."""


class HomingFailed(PlatformFault):
    """The platform's index was not seen while homing: the platform is not homed."""
    hint = ("check the platform encoder's index (Z) channel: its wiring, connector and signal "
            "level (nf-host status shows core.platform_homed); the platform was stopped where "
            "the search ended")


class EStop(DeviceFault):
    """The e-stop is active."""
    hint = "release the e-stop, then clear the fault and run again"


class RecordLoss(DeviceFault):
    """Records were lost (the board's FIFO overflowed or a sequence number is missing)."""
    hint = "switch the record stream on before starting, and keep the host reading"


class DataFileError(NfError):
    """A data file is missing, unreadable or malformed."""
    exit_code = 9
    hint = ("check the path and that nf-host find or record wrote it; --recover reads what is "
            "intact of a file that was cut off")


class FindFailed(NfError):
    """The north find failed: too few good samples."""
    exit_code = 10
    hint = "keep the base still, check the platform moves and the record flags, and find again"


class AccumulatorMismatch(NfError):
    """The board's moving-average accumulator disagrees with the host's sums of the same records.

    After a find, its result is printed (the azimuth is the host's, from the records) and
    ``nf-host`` exits with this code; with ``--estimator gateware`` the find fails with it."""
    exit_code = 11
    hint = ("the gateware is faulty or not the build this host expects: reload the instrument "
            "bitstream (make bitstream VARIANT=instrument) and find again; --estimator moving "
            "computes the same average from the records")


def exit_codes():
    """(code, class name, first docstring line) of every error kind, ascending by code."""
    seen = {}
    stack = [NfError]
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        seen.setdefault(cls.exit_code, []).append(cls)
    rows = [(EXIT_OK, "-", "Success.")]
    for code in sorted(seen):
        for cls in sorted(seen[code], key=lambda c: c.__name__):
            rows.append((code, cls.__name__, cls.__doc__.strip().splitlines()[0]))
    return rows
