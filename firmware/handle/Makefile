# The handle sketch for an Arduino Nano (ATmega328P, 16 MHz); the rules are in ../sketch.mk.
# Normally run through firmware/Makefile. Nano clones with the old bootloader upload at
# 57600 baud: make upload PORT=/dev/ttyUSB0 UPLOAD_BAUD=57600
SKETCH = handle
BOARD = AVR_NANO
VARIANT = eightanaloginputs
UPLOAD_BAUD ?= 115200
include ../sketch.mk
