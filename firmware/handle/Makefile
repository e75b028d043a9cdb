# arduino-mk build of the handle sketch for the ATmega328P (Debian: arduino-mk, arduino-core-avr,
# gcc-avr, avr-libc). Normally run through firmware/Makefile.
BOARD_TAG = nano
BOARD_SUB = atmega328
ARDUINO_DIR = /usr/share/arduino
ARDUINO_LIBS = common
USER_LIB_PATH = $(realpath ..)
OBJDIR = ../build/handle
TARGET = handle
# arduino-core-avr 1.8.7's WString.cpp needs DECIMAL_DIG, which gcc-avr 5.4 does not define.
CPPFLAGS += -DDECIMAL_DIG=17
include /usr/share/arduino/Arduino.mk
