// shoal fish firmware as an Arduino sketch (Arduino Nano, ATmega328P).
//
// This folder holds only the sketch; the sources are firmware/src/. Make a
// complete sketch folder with your fish's key header and build it:
//
//   make -C firmware sketch KEY_HEADER=fish3.h
//   arduino-cli compile --fqbn arduino:avr:nano firmware/build/shoal_fish
//   arduino-cli upload  --fqbn arduino:avr:nano -p /dev/ttyUSB0 firmware/build/shoal_fish
//
// (or open firmware/build/shoal_fish/shoal_fish.ino in the Arduino IDE).
// The firmware owns USART0, Timer1 and the ADC: do not use Serial, Servo or
// analogRead in this sketch. The Arduino core's Timer0 (millis) keeps running
// and costs a few cycles a millisecond.
#include "src/shoal_fish.h"

void setup() { shoal_setup(); }

void loop() { shoal_loop_once(); }
