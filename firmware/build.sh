#!/usr/bin/env bash
# Build the robot firmware with Debian's avr-gcc and arduino-core-avr (no arduino-mk, no Java).
#   firmware/build.sh            -> firmware/build/fintwin.elf and fintwin.hex, and the sizes
# Fails if flash use exceeds 75% or static RAM 60% of the ATmega328P.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${FINTWIN_FIRMWARE_BUILD:-$here/build}"
core=/usr/share/arduino/hardware/arduino/avr/cores/arduino
variant=/usr/share/arduino/hardware/arduino/avr/variants/standard
wire=/usr/share/arduino/hardware/arduino/avr/libraries/Wire/src
for tool in avr-gcc avr-g++ avr-objcopy avr-size; do
  command -v "$tool" >/dev/null || { echo "build.sh: $tool not found (apt-get install gcc-avr avr-libc)" >&2; exit 2; }
done
[ -d "$core" ] || { echo "build.sh: $core not found (apt-get install arduino-core-avr)" >&2; exit 2; }

mcu=atmega328p
flags=(-mmcu=$mcu -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
       -DDECIMAL_DIG=9 -DTWI_BUFFER_LENGTH=16 -Os -Wall -ffunction-sections -fdata-sections
       -I"$core" -I"$variant" -I"$wire" -I"$wire/utility" -I"$here/fintwin")
cflags=("${flags[@]}" -std=gnu11)
cxxflags=("${flags[@]}" -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive)
mkdir -p "$out/obj"
objs=()
compile() {   # source object [c|cpp]
  if [ "$3" = c ]; then avr-gcc "${cflags[@]}" -c "$1" -o "$2"; else avr-g++ "${cxxflags[@]}" -c "$1" -o "$2"; fi
  objs+=("$2")
}
for f in "$core"/*.c "$wire"/utility/twi.c; do compile "$f" "$out/obj/$(basename "$f").o" c; done
for f in "$core"/*.cpp "$wire"/Wire.cpp "$here"/fintwin/*.cpp; do compile "$f" "$out/obj/$(basename "$f").o" cpp; done
avr-g++ "${cxxflags[@]}" -x c++ -c "$here/fintwin/fintwin.ino" -o "$out/obj/fintwin.ino.o"
objs+=("$out/obj/fintwin.ino.o")
avr-gcc -mmcu=$mcu -Os -Wl,--gc-sections -o "$out/fintwin.elf" "${objs[@]}" -lm
avr-objcopy -O ihex -R .eeprom "$out/fintwin.elf" "$out/fintwin.hex"

read -r text data bss _ < <(avr-size -A "$out/fintwin.elf" | awk '
  $1==".text"{t=$2} $1==".data"{d=$2} $1==".bss"{b=$2} END{print t, d, b}')
flash=$((text + data)); ram=$((data + bss))
flash_max=32256      # 32 KiB less the 512-byte bootloader
ram_max=2048
flash_pct=$((100 * flash / flash_max)); ram_pct=$((100 * ram / ram_max))
echo "fintwin firmware: flash $flash of $flash_max bytes ($flash_pct%), static RAM $ram of $ram_max bytes ($ram_pct%)"
echo "  $out/fintwin.hex"
if [ "$flash_pct" -gt 75 ] || [ "$ram_pct" -gt 60 ]; then
  echo "build.sh: over budget (flash <= 75%, static RAM <= 60%)" >&2
  exit 1
fi
