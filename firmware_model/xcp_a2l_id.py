"""The A2L's identity for GET_ID: its name and CRC-32 (C: ``c/xcp_map.h`` XCP_A2L_*).

Written by the A2L's generator (``python -m tools.export_a2l``) each time it writes
the A2L, so the slave names the file that describes it; a test keeps the two in
agreement. Until an A2L is generated the CRC is 0.
"""

__all__ = ["A2L_CRC32", "A2L_NAME"]

A2L_NAME = "tlfm_fw"  # the A2L's file name without path and extension
A2L_CRC32 = 0x00000000  # CRC-32 (zlib's) of the A2L file's bytes
