# Host test of the link watchdog's rules (native gcc, not the firmware build).
CC ?= gcc
CFLAGS ?= -O1 -g -std=gnu11 -Wall -Wextra -Werror -Wdouble-promotion -Wno-unused-parameter

test: build/test_link_watchdog
	./build/test_link_watchdog

build/test_link_watchdog: test_link_watchdog.c ../src/link_watchdog.c $(wildcard stub/*.h)
	mkdir -p build
	$(CC) $(CFLAGS) -Istub -o $@ test_link_watchdog.c -lm

clean:
	rm -rf build

.PHONY: test clean
