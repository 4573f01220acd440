"""Constants of the data every layer shares (numbers only: importing this is free)."""

FRAME_DT = 0.1  # s, the INTERACTION dataset's 10 Hz recording period
