# The receiver sketch for an Arduino Uno (ATmega328P, 16 MHz); the rules are in ../sketch.mk.
# Normally run through firmware/Makefile.
SKETCH = receiver
BOARD = AVR_UNO
VARIANT = standard
UPLOAD_BAUD ?= 115200
include ../sketch.mk
