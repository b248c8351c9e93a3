# The rig's firmware (docs/firmware.md): `make` builds build/tentacle-rig.elf and .hex,
# `make flash PORT=/dev/ttyACM0` writes it with avrdude (Arduino Uno / Nano bootloader).
MCU ?= atmega328p
F_CPU ?= 16000000UL
BOARD ?= atmega328p
SRAM_BYTES ?= 2048
PORT ?= /dev/ttyACM0
# The robot build's draw-wire position sensor: its full stroke (mm) at AVcc.
POSITION_FULL_SCALE_MM ?= 2000
PROGRAMMER ?= arduino
FLASH_BAUD ?= 115200
CC = avr-gcc
OBJCOPY = avr-objcopy
SIZE = avr-size
BUILD = build
SRC = src/main.c src/frame.c src/wave.c src/hal_$(BOARD).c
CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -flto -std=gnu11 -Wall -Wextra -Werror \
         -ffunction-sections -fdata-sections -g
LDFLAGS = -mmcu=$(MCU) -Os -flto -Wl,--gc-sections -lm

.PHONY: all flash flash-robot clean size size-robot robot
all: $(BUILD)/tentacle-rig.hex size robot
# The robot build (docs/firmware.md, "The robot build"): three servo outputs and the
# position channel; `make flash-robot` writes it.
robot: $(BUILD)/tentacle-robot.hex size-robot

$(BUILD)/tentacle-rig.elf: $(SRC) src/*.h Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ $(SRC) $(LDFLAGS)

$(BUILD)/tentacle-robot.elf: $(SRC) src/*.h Makefile
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -DTENTACLE_ROBOT -DPOSITION_FULL_SCALE_MM=$(POSITION_FULL_SCALE_MM) -o $@ $(SRC) $(LDFLAGS)

$(BUILD)/%.hex: $(BUILD)/%.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# Flash and RAM use; the build fails when data + bss leave less than a quarter of the SRAM
# for the stack (interrupts nest on it).
size: $(BUILD)/tentacle-rig.elf
size-robot: $(BUILD)/tentacle-robot.elf
size size-robot:
	$(SIZE) --format=avr --mcu=$(MCU) $<
	@ram=$$($(SIZE) -A $< | awk '$$1==".data"||$$1==".bss"||$$1==".noinit"{s+=$$2} END{print s+0}'); \
	limit=$$(( $(SRAM_BYTES) * 3 / 4 )); \
	echo "static RAM $$ram of $(SRAM_BYTES) bytes (limit $$limit: 25% kept for the stack)"; \
	if [ $$ram -gt $$limit ]; then echo "error: static RAM $$ram > $$limit bytes" >&2; rm -f $<; exit 1; fi

flash: $(BUILD)/tentacle-rig.hex
	avrdude -p $(MCU) -c $(PROGRAMMER) -P $(PORT) -b $(FLASH_BAUD) -D -U flash:w:$<:i

flash-robot: $(BUILD)/tentacle-robot.hex
	avrdude -p $(MCU) -c $(PROGRAMMER) -P $(PORT) -b $(FLASH_BAUD) -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

# The co-simulation harness (libsimavr, Debian packages simavr libsimavr-dev libelf-dev).
HOST_CC ?= cc
SIMAVR_CFLAGS = $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
.PHONY: harness
harness: $(BUILD)/libtentacle-simavr.so
$(BUILD)/libtentacle-simavr.so: sim/harness.c Makefile
	@mkdir -p $(BUILD)
	$(HOST_CC) -O2 -Wall -Wextra -Werror -shared -fPIC $(SIMAVR_CFLAGS) -o $@ $< -lsimavr -lelf -lutil
