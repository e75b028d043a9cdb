# The trigger firmware: both sketches for the ATmega328P (sketch.mk), their logic's host unit
# tests (g++), and the simavr rig that runs both compiled firmwares together.
# Needs Debian's gcc-avr avr-libc arduino-core-avr libsimavr-dev, g++ and gcc (the project's
# `make firmware` installs them). The sketches are built by sketch.mk.
#   make            build everything and print flash/RAM use
#   make test       build, then run the host unit tests
CXX ?= g++
CC ?= gcc
BUILD := build
SIZE := avr-size
COMMON := $(wildcard common/*.cpp common/*.h)

.PHONY: all sketches size test clean

all: sketches $(BUILD)/host/test_trigger $(BUILD)/trigger_rig size

sketches: $(BUILD)/handle/handle.elf $(BUILD)/receiver/receiver.elf

# each sketch's build log is kept and shown only when the build fails
$(BUILD)/handle/handle.elf: handle/handle.ino handle/Makefile $(COMMON)
	@mkdir -p $(BUILD)
	@$(MAKE) -s -C handle > $(BUILD)/handle.log 2>&1 || { cat $(BUILD)/handle.log; exit 1; }
$(BUILD)/receiver/receiver.elf: receiver/receiver.ino receiver/Makefile $(COMMON)
	@mkdir -p $(BUILD)
	@$(MAKE) -s -C receiver > $(BUILD)/receiver.log 2>&1 || { cat $(BUILD)/receiver.log; exit 1; }

size: sketches
	@for s in handle receiver; do \
	  printf '%-9s ' $$s; \
	  $(SIZE) -A $(BUILD)/$$s/$$s.elf | awk '/^\.text|^\.data|^\.bss/ {v[$$1]=$$2} \
	    END {printf "flash %5d bytes (of 32768), RAM %4d bytes (of 2048) static\n", \
	    v[".text"]+v[".data"], v[".data"]+v[".bss"]}'; \
	done

$(BUILD)/host/test_trigger: tests/test_main.cpp tests/mini_json.h $(COMMON)
	@mkdir -p $(BUILD)/host
	$(CXX) -std=c++17 -O1 -Wall -Wextra -Werror -Icommon -o $@ tests/test_main.cpp common/*.cpp

$(BUILD)/trigger_rig: sim/trigger_rig.c
	@mkdir -p $(BUILD)
	$(CC) -O2 -Wall -Wextra -Werror -I/usr/include/simavr -o $@ sim/trigger_rig.c -lsimavr -lutil

test: all
	$(BUILD)/host/test_trigger protocol/test_vectors.json

clean:
	rm -rf $(BUILD)
