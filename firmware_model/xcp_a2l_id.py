"""The A2L's identity for GET_ID: its name and CRC-32 (C: ``c/xcp_map.h`` XCP_A2L_*).

Written with the A2L by ``python -m tools.export_a2l --id-out`` (its docstring says what
the CRC covers), so the slave names the file that describes it.
"""

__all__ = ["A2L_CRC32", "A2L_NAME"]

A2L_NAME = "tlfm_fw"  # the A2L's file name without path and extension
A2L_CRC32 = 0x11561C85  # CRC-32 (zlib's) of the A2L's bytes, its EPK string empty
