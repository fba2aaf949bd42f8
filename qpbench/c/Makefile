# Makefile of a controller exported by qpbench (qpbench export-controller).
#
#   make                                libqpbench_controller.a and ./driver
#   make DAQP_INCLUDE=... DAQP_LIB=...   against another build of the same DAQP (docs/deploy.md)
#   make DAQP_LDLIBS=$(DAQP_LIB)/libdaqpstat.a   casadi's DAQP linked statically (no rpath needed)
#   make DAQP_SRC=.../daqp-X/csrc       DAQP's own sources compiled into the library: no other library
#                                       (the release of @DAQP_RELEASE@; docs/deploy.md)
#
# DAQP_INCLUDE: the folder of the DAQP headers the controller includes; DAQP_LIB: the folder of the
# DAQP library.  The defaults are the DAQP that exported this controller: @DAQP_ORIGIN@.
CONTROLLER = @CONTROLLER@
DAQP_INCLUDE ?= @DAQP_INCLUDE@
DAQP_LIB ?= @DAQP_LIB@
DAQP_LDLIBS ?= @DAQP_LDLIBS@
CFLAGS ?= -O2
OBJECTS = $(CONTROLLER).o qpbench_casadi.o
HEADERS = qpbench_controller.h qpbench_common.h qpbench_tick_api.h qpbench_model.h qpbench_casadi.h @HEADERS@

ifdef DAQP_SRC
# DAQP's sources with the flags of its Python wheel (its setup.py).
DAQP_CFLAGS = -O3 -DPROFILING -fassociative-math -fno-signed-zeros -fno-trapping-math -fPIC -I$(DAQP_SRC)/include
DAQP_OBJECTS = $(addprefix daqp_,$(notdir $(patsubst %.c,%.o,$(wildcard $(DAQP_SRC)/src/*.c))))
OBJECTS += $(DAQP_OBJECTS)
DAQP_LDLIBS =
daqp_%.o: $(DAQP_SRC)/src/%.c
	$(CC) $(DAQP_CFLAGS) -c $< -o $@
endif

all: libqpbench_controller.a driver

$(CONTROLLER).o qpbench_casadi.o: %.o: %.c $(HEADERS)
	$(CC) $(CFLAGS) -fPIC -I$(DAQP_INCLUDE) -c $< -o $@

libqpbench_controller.a: $(OBJECTS)
	$(AR) rcs $@ $(OBJECTS)

driver: driver.c libqpbench_controller.a $(HEADERS)
	$(CC) $(CFLAGS) driver.c libqpbench_controller.a $(DAQP_LDLIBS) -lm -o $@

clean:
	rm -f $(OBJECTS) libqpbench_controller.a driver

.PHONY: all clean
