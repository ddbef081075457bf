# Build a host program around vdsl-generated C: `make` (needs vdslc on PATH or VDSLC set).
VDSLC ?= vdslc
CC    ?= cc
CFLAGS ?= -O2 -std=c99 -Wall

embed: main.c field.c field.h
	$(CC) $(CFLAGS) -o $@ main.c field.c -lm

field.c field.h: ../pyro.vol
	$(VDSLC) emit ../pyro.vol --target c --field pyro -o field.c

clean:
	rm -f embed field.c field.h
