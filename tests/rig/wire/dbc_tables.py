"""The DBC's value tables of its 1-bit flags, as test_dbc.py and test_dbc_tools.py expect them."""

FLAG_TABLES = {
    "TorqueCmd_Sat1": {0: "IN_RANGE", 1: "SATURATED"},
    "TorqueCmd_Sat2": {0: "IN_RANGE", 1: "SATURATED"},
    "TorqueCmd_Fault": {0: "NO_FAULT", 1: "FAULT"},
    "SensorLink1_Sat": {0: "IN_RANGE", 1: "SATURATED"},
    "SensorLink2_Sat": {0: "IN_RANGE", 1: "SATURATED"},
}
