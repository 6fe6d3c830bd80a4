# Out-of-tree app-layer build of the link watchdog (param/log group `linkwd`).
#
# The firmware's own Makefile does the work (Kbuild): this folder's Kbuild
# files name what to compile, app-config is merged into the firmware's .config
# (it enables the app layer), and everything is built under ./build.
#
#   make CRAZYFLIE_BASE=/path/to/crazyflie-firmware        # build/cf2.bin
#   make CRAZYFLIE_BASE=/path/to/crazyflie-firmware cload  # flash over radio

# Path to a checkout of bitcraze/crazyflie-firmware (with its submodules).
CRAZYFLIE_BASE ?= ../../../../crazyflie-firmware

ifeq ($(wildcard $(CRAZYFLIE_BASE)/tools/make/oot.mk),)
$(error CRAZYFLIE_BASE=$(CRAZYFLIE_BASE) is not a crazyflie-firmware checkout; \
  run make CRAZYFLIE_BASE=/path/to/crazyflie-firmware)
endif

# This folder, also when invoked as make -C <dir>.
OOT := $(CURDIR)
OOT_CONFIG := $(CURDIR)/app-config

include $(CRAZYFLIE_BASE)/tools/make/oot.mk
