# Builds bdot_obc against a libcsp 2.x build with its SocketCAN driver (static, so the binary
# runs on a board or in a VM without libcsp installed).
#   make LIBCSP=/path/to/libcsp     (a folder with include/csp/ and lib/libcsp.a)
# Debian needs libsocketcan-dev for -l:libsocketcan.a.
LIBCSP ?= ../../../../shared/tools/libcsp
CC ?= gcc
# -ffp-contract=off: no fused multiply-adds, so the law's doubles round as the reference's.
CFLAGS ?= -O2 -Wall -Wextra -ffp-contract=off
OUT ?= bdot_obc

$(OUT): bdot_obc.c
	$(CC) $(CFLAGS) -I $(LIBCSP)/include -o $@ bdot_obc.c $(LIBCSP)/lib/libcsp.a \
		-l:libsocketcan.a -lpthread -lrt -lm -static

clean:
	rm -f bdot_obc

.PHONY: clean
