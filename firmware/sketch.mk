# Builds one sketch for the ATmega328P at 16 MHz: avr-gcc against Debian's arduino-core-avr
# with the flags of its platform.txt (what the Arduino IDE runs), without the IDE (a Java
# program) or arduino-mk (which depends on it). Included by handle/Makefile and
# receiver/Makefile after they set SKETCH, BOARD, VARIANT and UPLOAD_BAUD.
#   make            build ../build/$(SKETCH)/$(SKETCH).elf and .hex
#   make upload PORT=/dev/ttyUSB0     flash it through the bootloader (needs avrdude)
CORE_DIR ?= /usr/share/arduino/hardware/arduino/avr
OBJDIR := ../build/$(SKETCH)
MCU := atmega328p
PORT ?= /dev/ttyACM0

# arduino-core-avr 1.8.7's WString.cpp needs DECIMAL_DIG, which gcc-avr 5.4 does not define.
DEFS := -mmcu=$(MCU) -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_$(BOARD) -DARDUINO_ARCH_AVR \
        -DDECIMAL_DIG=17
INCLUDES := -I$(CORE_DIR)/cores/arduino -I$(CORE_DIR)/variants/$(VARIANT) -I../common
CFLAGS := -g -Os -std=gnu11 -ffunction-sections -fdata-sections -MMD -flto -fno-fat-lto-objects
CXXFLAGS := -g -Os -std=gnu++11 -fpermissive -fno-exceptions -ffunction-sections \
            -fdata-sections -fno-threadsafe-statics -MMD -flto
ASFLAGS := -g -x assembler-with-cpp -flto -MMD
# warnings on for our code; the core is built as the IDE builds it, warnings off (-w)
WARN := -Wall -Wextra

CORE := $(CORE_DIR)/cores/arduino
CORE_OBJ := $(patsubst $(CORE)/%,$(OBJDIR)/core/%.o,\
              $(wildcard $(CORE)/*.c $(CORE)/*.cpp $(CORE)/*.S))
COMMON_OBJ := $(patsubst ../common/%,$(OBJDIR)/common/%.o,$(wildcard ../common/*.cpp))
SKETCH_OBJ := $(OBJDIR)/$(SKETCH).ino.o

.PHONY: all upload
all: $(OBJDIR)/$(SKETCH).hex

$(OBJDIR)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	avr-gcc -c -w $(CFLAGS) $(DEFS) $(INCLUDES) -o $@ $<
$(OBJDIR)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	avr-g++ -c -w $(CXXFLAGS) $(DEFS) $(INCLUDES) -o $@ $<
$(OBJDIR)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	avr-gcc -c -w $(ASFLAGS) $(DEFS) $(INCLUDES) -o $@ $<
$(OBJDIR)/core.a: $(CORE_OBJ)
	rm -f $@
	avr-gcc-ar rcs $@ $^

$(OBJDIR)/common/%.cpp.o: ../common/%.cpp
	@mkdir -p $(@D)
	avr-g++ -c $(WARN) $(CXXFLAGS) $(DEFS) $(INCLUDES) -o $@ $<
# a sketch is C++ with Arduino.h included first
$(SKETCH_OBJ): $(SKETCH).ino
	@mkdir -p $(@D)
	avr-g++ -c $(WARN) $(CXXFLAGS) $(DEFS) $(INCLUDES) -x c++ -include Arduino.h -o $@ $<

$(OBJDIR)/$(SKETCH).elf: $(SKETCH_OBJ) $(COMMON_OBJ) $(OBJDIR)/core.a
	avr-gcc -w -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections -mmcu=$(MCU) -o $@ \
	  $(SKETCH_OBJ) $(COMMON_OBJ) $(OBJDIR)/core.a -lm
$(OBJDIR)/$(SKETCH).hex: $(OBJDIR)/$(SKETCH).elf
	avr-objcopy -O ihex -R .eeprom $< $@

upload: $(OBJDIR)/$(SKETCH).hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$<:i

-include $(wildcard $(OBJDIR)/*.d $(OBJDIR)/*/*.d)
