"""CiA 402 servo drives over CANopen: the standard objects, state-machine codes and the
FHA-14C-100 scaling (:mod:`.objects`). The emulated drive is
:mod:`exocore.emulators.cia402_drive`; canopen's ``BaseNode402`` checks it independently."""

from exocore.bridges.cia402.objects import (
    FHA_14C_100_DRIVE,
    Fha14cDrive,
    build_object_dictionary,
    decode_statusword,
    emcy_text,
)

__all__ = ["FHA_14C_100_DRIVE", "Fha14cDrive", "build_object_dictionary", "decode_statusword",
           "emcy_text"]
