"""Bosch BNO055 9-axis IMU with sensor fusion, over I2C or UART: chip facts.

Sources: the datasheet BST-BNO055-DS000-14 rev 1.4 ([BNO-DS pNN], NN the page); the Linux
drivers ``drivers/iio/imu/bno055/bno055.c`` [LNX-bno055.c] and ``bno055_ser_core.c``
[LNX-bno055-ser]; adafruit/Adafruit_BNO055 ``Adafruit_BNO055.h`` [ADA-BNO-h] and the comment
block of its ``getSystemStatus()`` [ADA-BNO-status]; adafruit/Adafruit_CircuitPython_BNO055
[ADA-BNO-py]; raw register bytes of a real chip in the mbientlab forum post
mbientlab.com/community/discussion/comment/1783 [MBIENT].

Facts only: register addresses, field bits, IDs, mode codes, status codes and the UART
framing. The LSB scales of the outputs (100 LSB per m/s^2, 16 LSB per degree, ...) are
conversions and not here: the driver decodes with its transcription of [BNO-DS p33], the
device model encodes with its own, so the one checks the other. Timing is not here either:
the driver waits the datasheet times plus a margin, the model switches after the typical ones.
"""

from __future__ import annotations

# I2C address: COM3 low / high [BNO-DS p91]
I2C_ADDRESS = 0x28
I2C_ADDRESS_ALT = 0x29

# identity, reset values of 0x00..0x03 [BNO-DS p55], [ADA-BNO-h], [LNX-bno055.c]
CHIP_ID = 0xA0
ACC_ID = 0xFB
MAG_ID = 0x32
GYR_ID = 0x0F
SW_REV_ID = 0x0311  # a real chip's SW_REV 0x04/0x05 [MBIENT]
BL_REV_ID = 0x15  # a real chip's BL_REV 0x06 [MBIENT]
ST_ALL_PASS = 0x0F  # ST_RESULT bit0 ACC, bit1 MAG, bit2 GYR, bit3 MCU [ADA-BNO-h], [LNX-bno055.c]

# page-0 register addresses [ADA-BNO-h], [LNX-bno055.c], [BNO-DS p53]
REG_CHIP_ID = 0x00
REG_ACC_ID = 0x01
REG_MAG_ID = 0x02
REG_GYR_ID = 0x03
REG_SW_REV_ID = 0x04  # 2 bytes, LSB first
REG_BL_REV_ID = 0x06
REG_PAGE_ID = 0x07  # on both pages [LNX-bno055.c], [ADA-BNO-py]
REG_ACC_DATA = 0x08  # ACC_DATA_X_LSB: first of the output words
REG_MAG_DATA = 0x0E
REG_GYR_DATA = 0x14
REG_EUL_DATA = 0x1A  # heading, roll, pitch
REG_QUA_DATA = 0x20  # w, x, y, z
REG_LIA_DATA = 0x28
REG_GRV_DATA = 0x2E
REG_TEMP = 0x34  # s8
REG_CALIB_STAT = 0x35
REG_ST_RESULT = 0x36
REG_INT_STA = 0x37
REG_SYS_CLK_STATUS = 0x38
REG_SYS_STATUS = 0x39
REG_SYS_ERR = 0x3A
REG_UNIT_SEL = 0x3B
# 0x3C is reserved: the Linux driver treats it as unreadable [LNX-bno055.c]
REG_OPR_MODE = 0x3D
REG_PWR_MODE = 0x3E
REG_SYS_TRIGGER = 0x3F
REG_TEMP_SOURCE = 0x40
REG_AXIS_MAP_CONFIG = 0x41
REG_AXIS_MAP_SIGN = 0x42
REG_SIC_MATRIX = 0x43  # 9 s16 words, 0x43..0x54
REG_ACC_OFFSET = 0x55  # offsets ACC, MAG, GYR (3 s16 each), then ACC_RADIUS, MAG_RADIUS
REG_MAG_OFFSET = 0x5B
REG_GYR_OFFSET = 0x61
REG_ACC_RADIUS = 0x67
REG_MAG_RADIUS = 0x69
# page 1 [ADA-BNO-py], [LNX-bno055.c]
REG_ACC_CONFIG = 0x08
REG_MAG_CONFIG = 0x09
REG_GYR_CONFIG_0 = 0x0A
REG_GYR_CONFIG_1 = 0x0B
REG_UNIQUE_ID = 0x50  # 16 bytes, 0x50..0x5F

DATA_FIRST = REG_ACC_DATA
DATA_LAST = REG_SYS_ERR
BURST_LEN = DATA_LAST - DATA_FIRST + 1  # 51 bytes, under the 128-byte UART limit [BNO-DS p94]
OUTPUT_WORDS = 22  # the s16 little-endian words 0x08..0x33: ACC, MAG, GYR, EUL, QUA, LIA, GRV
CALIB_PROFILE_LEN = 22  # 0x55..0x6A [ADA-BNO-h], [LNX-bno055.c]
AXIS_MAP_CONFIG_RESET = 0x24  # [BNO-DS p24]
AXIS_MAP_SIGN_RESET = 0x00

# OPR_MODE values [BNO-DS p21 Table 3-5], [ADA-BNO-h]
OPR_MODES: dict[str, int] = {
    "CONFIG": 0x00, "ACCONLY": 0x01, "MAGONLY": 0x02, "GYROONLY": 0x03, "ACCMAG": 0x04,
    "ACCGYRO": 0x05, "MAGGYRO": 0x06, "AMG": 0x07, "IMU": 0x08, "COMPASS": 0x09,
    "M4G": 0x0A, "NDOF_FMC_OFF": 0x0B, "NDOF": 0x0C,
}
OPR_CONFIG = 0x00
FUSION_MODES = frozenset(range(0x08, 0x0D))  # fusion outputs exist only here [ADA-BNO-py]
OPR_MODE_MASK = 0x0F  # low nibble is the mode; NOT Adafruit's 0x00001111 [ADA-BNO-py]
# which sensors each operating mode powers [BNO-DS p20 Table 3-3]
ACC_MODES = frozenset({0x01, 0x04, 0x05, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C})
MAG_MODES = frozenset({0x02, 0x04, 0x06, 0x07, 0x09, 0x0A, 0x0B, 0x0C})
GYR_MODES = frozenset({0x03, 0x05, 0x06, 0x07, 0x08, 0x0B, 0x0C})

PWR_NORMAL = 0x00  # PWR_MODE [ADA-BNO-h], [LNX-bno055.c]
SYS_TRIGGER_RST_SYS = 0x20  # bit 5 [LNX-bno055.c]
SYS_TRIGGER_CLK_SEL = 0x80  # bit 7, external crystal [LNX-bno055.c]

# UNIT_SEL bits [BNO-DS p30], [LNX-bno055.c]
UNIT_ACC_MG = 0x01
UNIT_GYR_RPS = 0x02
UNIT_EUL_RAD = 0x04
UNIT_TEMP_F = 0x10
UNIT_ORI_ANDROID = 0x80
UNIT_SEL_MASK = UNIT_ACC_MG | UNIT_GYR_RPS | UNIT_EUL_RAD | UNIT_TEMP_F | UNIT_ORI_ANDROID

# SYS_STATUS / SYS_ERR codes [ADA-BNO-status]
SYS_STATUS_IDLE = 0
SYS_STATUS_ERROR = 1
SYS_STATUS_FUSION = 5
SYS_STATUS_NO_FUSION = 6
SYS_STATUS_TEXT = {
    0: "idle", 1: "system error", 2: "initializing peripherals", 3: "system initialization",
    4: "executing self-test", 5: "sensor fusion algorithm running",
    6: "system running without fusion algorithm",
}
SYS_ERR_TEXT = {
    0: "no error", 1: "peripheral initialization error", 2: "system initialization error",
    3: "self-test result failed", 4: "register map value out of range",
    5: "register map address out of range", 6: "register map write error",
    7: "low-power mode not available for selected operation mode",
    8: "accelerometer power mode not available", 9: "fusion algorithm configuration error",
    0xA: "sensor configuration error",
}

# UART framing [BNO-DS p94], [LNX-bno055-ser]:
#   write  TX AA 00 <reg> <len> <data...>   RX EE <status>
#   read   TX AA 01 <reg> <len>             RX BB <len> <data...> or EE <status>
UART_START = 0xAA
UART_CMD_WRITE = 0x00
UART_CMD_READ = 0x01
UART_REPLY_READ = 0xBB
UART_REPLY_STATUS = 0xEE
UART_MAX_LEN = 128  # data bytes per command [BNO-DS p94]
UART_WRITE_SUCCESS = 0x01
UART_READ_FAIL = 0x02
UART_WRITE_FAIL = 0x03
UART_INVALID_ADDRESS = 0x04
UART_WRITE_DISABLED = 0x05
UART_WRONG_START_BYTE = 0x06
UART_BUS_OVER_RUN = 0x07
UART_MAX_LENGTH = 0x08
UART_MIN_LENGTH = 0x09
UART_RECEIVE_CHAR_TIMEOUT = 0x0A
UART_STATUS_NAMES = {
    0x01: "WRITE_SUCCESS", 0x02: "READ_FAIL", 0x03: "WRITE_FAIL",
    0x04: "REGMAP_INVALID_ADDRESS", 0x05: "REGMAP_WRITE_DISABLED", 0x06: "WRONG_START_BYTE",
    0x07: "BUS_OVER_RUN_ERROR", 0x08: "MAX_LENGTH_ERROR", 0x09: "MIN_LENGTH_ERROR",
    0x0A: "RECEIVE_CHARACTER_TIMEOUT",
}
