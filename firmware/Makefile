# The fish's firmware. `make -C firmware` builds build/shoal_fish.{elf,hex} for
# the ATmega328P with Debian's gcc-avr + avr-libc and fails if the flash or
# static RAM budget is exceeded.
#
#   make -C firmware                      firmware, dev key (fish 1, public!)
#   make -C firmware KEY_HEADER=fish3.h   firmware with a real key header
#   make -C firmware WATCHDOG=0           without the watchdog (old Nano bootloader)
#   make -C firmware test                 host tests of the pure modules
#   make -C firmware sim                  the simavr runner, build/shoal-simavr
#   make -C firmware simtest              the ELF in simavr, end to end (~25 s),
#                                         after gait-selftest (gait.c on the AVR = on the host)
#   make -C firmware sketch               build/shoal_fish/: an Arduino sketch
#   make -C firmware flash PORT=/dev/ttyUSB0
#
# Needs: apt-get install gcc-avr avr-libc (firmware), simavr libsimavr-dev
# (sim), avrdude (flash).

MCU      := atmega328p
F_CPU    := 16000000UL
BUILD    := build
KEY_HEADER ?= src/shoal_key_dev.h
WATCHDOG ?= 1

# Budgets: 32 KiB flash less the 2 KiB bootloader, and 1.5 KiB of the 2 KiB
# of RAM for static data (the rest is stack; its high water is measured in
# the emulator, see BENCHMARKS.md, "Fish firmware on the chip").
FLASH_BUDGET := 30720
RAM_BUDGET   := 1536

AVR_CC   := avr-gcc
AVR_SIZE := avr-size
AVR_OBJCOPY := avr-objcopy
AVR_CFLAGS := -std=gnu11 -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -g \
	-Wall -Wextra -Werror -Wno-unused-parameter \
	-ffunction-sections -fdata-sections -fshort-enums -DSHOAL_WATCHDOG=$(WATCHDOG)
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

PURE := crc16 cobs sha256 frame gait link persist
SRCS := $(PURE) key main_avr
OBJS := $(SRCS:%=$(BUILD)/avr/%.o)
KEY_ABS := $(abspath $(KEY_HEADER))

HOST_CC ?= cc
HOST_CFLAGS := -std=gnu11 -O2 -Wall -Wextra -Werror -Wno-unused-parameter
# the host tests run under AddressSanitizer and UBSan: any overrun is an error
HOST_TEST_CFLAGS := $(HOST_CFLAGS) -g -fsanitize=address,undefined -fno-sanitize-recover=all

SIMAVR_CFLAGS := -std=gnu11 -O2 -Wall -Wextra -I/usr/include/simavr -I/usr/include/simavr/parts
SIMAVR_LIBS := -lsimavr -lutil

.PHONY: all test sim simtest sketch flash clean size gait-selftest sketch-check
all: $(BUILD)/shoal_fish.hex size

# What the objects were built with (flags, which key header and its content):
# rewritten only when that changes, so switching KEY_HEADER or WATCHDOG always
# rebuilds, even to an older header file.
BUILD_CONFIG = $(AVR_CFLAGS) key=$(KEY_ABS) $(shell sha256sum $(KEY_ABS) 2>/dev/null | cut -c1-64)
$(BUILD)/avr/config.txt: FORCE | $(BUILD)/avr
	@echo '$(BUILD_CONFIG)' | cmp -s - $@ || echo '$(BUILD_CONFIG)' > $@
.PHONY: FORCE
FORCE:

$(BUILD)/avr/%.o: src/%.c src/*.h $(BUILD)/avr/config.txt | $(BUILD)/avr
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@

$(BUILD)/avr/key.o: src/key.c src/keys.h $(KEY_ABS) $(BUILD)/avr/config.txt | $(BUILD)/avr
	@if [ "$(KEY_ABS)" = "$(abspath src/shoal_key_dev.h)" ]; then \
	  echo "NOTE: building with the public development key (fish 1); a real fish needs KEY_HEADER=... or an EEPROM key"; fi
	$(AVR_CC) $(AVR_CFLAGS) -DSHOAL_KEY_HEADER='"$(KEY_ABS)"' -c $< -o $@

$(BUILD)/shoal_fish.elf: $(OBJS)
	$(AVR_CC) $(AVR_LDFLAGS) $^ -o $@

$(BUILD)/shoal_fish.hex: $(BUILD)/shoal_fish.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# text + data is what goes to flash (data's initial values live there too);
# data + bss is the static RAM.
size: $(BUILD)/shoal_fish.elf
	@$(AVR_SIZE) --format=berkeley $< | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) \
	  'NR==2 { flash=$$1+$$2; ram=$$2+$$3; \
	    printf "flash %d / %d bytes (%.1f%%), static RAM %d / %d bytes (%.1f%%)\n", \
	      flash, fb, 100*flash/fb, ram, rb, 100*ram/rb; \
	    if (flash > fb) { print "FLASH BUDGET EXCEEDED"; exit 1 } \
	    if (ram > rb) { print "RAM BUDGET EXCEEDED"; exit 1 } }'

$(BUILD)/avr $(BUILD)/host:
	mkdir -p $@

# ---- host: the pure modules compiled with cc, and their tests ----
$(BUILD)/host/test_pure: host/test_pure.c $(PURE:%=src/%.c) src/*.h | $(BUILD)/host
	$(HOST_CC) $(HOST_TEST_CFLAGS) -o $@ host/test_pure.c $(PURE:%=src/%.c)

$(BUILD)/host/gait_harness: host/gait_harness.c src/gait.c src/gait.h | $(BUILD)/host
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/gait_harness.c src/gait.c

test: $(BUILD)/host/test_pure $(BUILD)/host/gait_harness
	$(BUILD)/host/test_pure

# ---- the simavr runner ----
sim: $(BUILD)/shoal-simavr $(BUILD)/shoal_fish.elf

$(BUILD)/shoal-simavr: simavr/shoal_simavr.c src/persist.c src/crc16.c src/persist.h | $(BUILD)/host
	$(HOST_CC) $(SIMAVR_CFLAGS) -o $@ simavr/shoal_simavr.c src/persist.c src/crc16.c $(SIMAVR_LIBS)

# ---- an Arduino sketch folder with the same sources ----
sketch:
	rm -rf $(BUILD)/shoal_fish
	mkdir -p $(BUILD)/shoal_fish/src
	cp shoal_fish/shoal_fish.ino $(BUILD)/shoal_fish/
	cp $(SRCS:%=src/%.c) src/*.h $(BUILD)/shoal_fish/src/
	cp $(KEY_ABS) $(BUILD)/shoal_fish/src/shoal_key.h
	@echo "sketch: $(BUILD)/shoal_fish (arduino-cli compile --fqbn arduino:avr:nano $(BUILD)/shoal_fish)"

PORT ?= /dev/ttyUSB0
flash: $(BUILD)/shoal_fish.hex
	avrdude -p m328p -c arduino -P $(PORT) -b 115200 -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

# ---- the firmware ELF in simavr against an independent Python ground ----
simtest: sim $(BUILD)/host/gait_harness gait-selftest
	python3 simavr/simtest.py

# ---- the gait generator computes the same on the AVR as on the host ----
.PHONY: gait-selftest
gait-selftest: $(BUILD)/shoal-simavr | $(BUILD)/host $(BUILD)/avr
	$(HOST_CC) $(HOST_CFLAGS) -o $(BUILD)/host/gait_selftest host/gait_selftest.c src/gait.c src/crc16.c
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $(BUILD)/gait_selftest.elf host/gait_selftest.c src/gait.c src/crc16.c
	@rm -f $(BUILD)/gait_selftest.eep
	@$(BUILD)/shoal-simavr --fast --eeprom $(BUILD)/gait_selftest.eep $(BUILD)/gait_selftest.elf > $(BUILD)/gait_selftest.out 2>/dev/null
	@host=$$($(BUILD)/host/gait_selftest); \
	avr=$$(python3 -c "import sys; b=open('$(BUILD)/gait_selftest.eep','rb').read(10); print('%04x %08x %d' % (int.from_bytes(b[0:2],'little'), int.from_bytes(b[2:6],'little'), int.from_bytes(b[6:10],'little')))"); \
	echo "host: $$host"; echo "avr:  $$avr ($$(grep '^exit' $(BUILD)/gait_selftest.out))"; \
	test "$$host" = "$$avr" && echo "gait-selftest: the AVR computes every sample as the host does"

# ---- the Arduino sketch, compiled against Debian's arduino-core-avr with
# plain avr-gcc (what the IDE does, minus its preprocessor), to check that the
# sketch links with the Arduino core (no ISR clashes) and fits. WString.cpp
# is left out: it needs a newer avr-gcc than Debian's 5.4, and nothing uses it.
ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
ARD_FLAGS := -mmcu=$(MCU) -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_NANO -DARDUINO_ARCH_AVR \
	-Os -ffunction-sections -fdata-sections -I$(ARDUINO_AVR)/cores/arduino \
	-I$(ARDUINO_AVR)/variants/eightanaloginputs
.PHONY: sketch-check
sketch-check: sketch
	rm -rf $(BUILD)/arduino && mkdir -p $(BUILD)/arduino/core
	for f in $(ARDUINO_AVR)/cores/arduino/*.c; do \
	  $(AVR_CC) -std=gnu11 $(ARD_FLAGS) -c $$f -o $(BUILD)/arduino/core/$$(basename $$f).o || exit 1; done
	for f in $(filter-out %/WString.cpp,$(wildcard $(ARDUINO_AVR)/cores/arduino/*.cpp)); do \
	  avr-g++ -std=gnu++11 -fno-exceptions -fno-threadsafe-statics $(ARD_FLAGS) -c $$f \
	    -o $(BUILD)/arduino/core/$$(basename $$f).o || exit 1; done
	for f in $(ARDUINO_AVR)/cores/arduino/*.S; do \
	  $(AVR_CC) $(ARD_FLAGS) -x assembler-with-cpp -c $$f -o $(BUILD)/arduino/core/$$(basename $$f).o || exit 1; done
	avr-gcc-ar rcs $(BUILD)/arduino/core.a $(BUILD)/arduino/core/*.o
	(echo '#include <Arduino.h>'; cat $(BUILD)/shoal_fish/shoal_fish.ino) > $(BUILD)/arduino/sketch.cpp
	avr-g++ -std=gnu++11 -fno-exceptions $(ARD_FLAGS) -I$(BUILD)/shoal_fish -c $(BUILD)/arduino/sketch.cpp \
	  -o $(BUILD)/arduino/sketch.o
	for f in $(BUILD)/shoal_fish/src/*.c; do \
	  $(AVR_CC) -std=gnu11 $(ARD_FLAGS) -Wall -Wextra -Werror -Wno-unused-parameter -c $$f \
	    -o $(BUILD)/arduino/$$(basename $$f).o || exit 1; done
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $(BUILD)/arduino/shoal_fish_arduino.elf \
	  $(BUILD)/arduino/sketch.o $(BUILD)/arduino/*.c.o $(BUILD)/arduino/core.a
	@$(AVR_SIZE) --format=berkeley $(BUILD)/arduino/shoal_fish_arduino.elf | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) \
	  'NR==2 { printf "arduino sketch: flash %d / %d, static RAM %d / %d\n", $$1+$$2, fb, $$2+$$3, rb; \
	    if ($$1+$$2 > fb || $$2+$$3 > rb) exit 1 }'
