# Builds the two sketches for the Arduino Uno (ATmega328P, 16 MHz) with avr-gcc and the Arduino
# core sources of the Debian package arduino-core-avr (no IDE), and the simulator harnesses
# (host C programs linked against simavr). Everything lands in build/.
#
#   make            the firmware (.elf, .hex) and the simulators
#   make size       flash and RAM use of each sketch (avr-size)
#   make flash-gauge PORT=/dev/ttyACM0    (or flash-motor): upload with avrdude (Uno bootloader)
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO_AVR)/cores/arduino
VARIANT := $(ARDUINO_AVR)/variants/standard
BUILD := build
MCU := atmega328p
F_CPU := 16000000L
PORT ?= /dev/ttyACM0

AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_AR := avr-ar
DEFS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
INCS := -I$(CORE) -I$(VARIANT)
OPT := -Os -g -ffunction-sections -fdata-sections -Wall
AVR_CFLAGS := $(DEFS) $(INCS) $(OPT) -std=gnu11
AVR_CXXFLAGS := $(DEFS) $(INCS) $(OPT) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
	-fpermissive -fno-rtti -DDECIMAL_DIG=__DECIMAL_DIG__  # avr-gcc 5 float.h lacks it in C++11
# The sketches themselves: warnings are errors.
SKETCH_FLAGS := $(DEFS) $(INCS) $(OPT) -Wextra -Werror -std=gnu++11 -fno-exceptions \
	-fno-threadsafe-statics -fno-rtti -x c++ -include Arduino.h
LDFLAGS := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_SRC := $(wildcard $(CORE)/*.c $(CORE)/*.cpp $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_SRC))

SIM_CFLAGS := -O2 -g -Wall -Wextra -Werror -std=gnu11 $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIM_LIBS := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lm

SKETCHES := gauge motor
ELFS := $(foreach s,$(SKETCHES),$(BUILD)/$(s)/$(s).elf)
HEXES := $(ELFS:.elf=.hex)
# The gauge at the protocol's nominal 115200 baud: too slow for 1 kHz (tests show the drops).
SLOW_GAUGE := $(BUILD)/gauge115200/gauge.elf
SIMS := $(BUILD)/sim/gauge_sim $(BUILD)/sim/motor_sim

.PHONY: all firmware sim size clean flash-gauge flash-motor
all: firmware sim
firmware: $(HEXES) $(SLOW_GAUGE)
sim: $(SIMS)

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) $(DEFS) $(INCS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/core/libcore.a: $(CORE_OBJ)
	rm -f $@
	$(AVR_AR) rcs $@ $^

$(BUILD)/%.o: %.ino
	@mkdir -p $(@D)
	$(AVR_CXX) $(SKETCH_FLAGS) -c $< -o $@
$(BUILD)/gauge115200/gauge.o: gauge/gauge.ino
	@mkdir -p $(@D)
	$(AVR_CXX) $(SKETCH_FLAGS) -DGAUGE_BAUD=115200UL -c $< -o $@
$(BUILD)/%.elf: $(BUILD)/%.o $(BUILD)/core/libcore.a
	$(AVR_CC) $(LDFLAGS) -o $@ $< $(BUILD)/core/libcore.a -lm
$(BUILD)/%.hex: $(BUILD)/%.elf
	avr-objcopy -O ihex -R .eeprom $< $@

$(BUILD)/sim/%: sim/%.c sim/simcommon.c sim/simcommon.h
	@mkdir -p $(@D)
	$(CC) $(SIM_CFLAGS) -o $@ $< sim/simcommon.c $(SIM_LIBS)

size: $(ELFS)
	@for elf in $(ELFS); do avr-size --format=avr --mcu=$(MCU) $$elf; done

flash-gauge: $(BUILD)/gauge/gauge.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i
flash-motor: $(BUILD)/motor/motor.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
