/*
 * bdot_obc: a B-dot on-board computer for the qli-hil bench, on a stock libcsp 2.x.
 *
 * It joins the bench as the flight computer over CSP on a SocketCAN interface and does what
 * protocol/PROTOCOL.md asks of one: it takes the plant's Sync, Gyro, Mag and PlantHeartbeat
 * packets (CSP ports 9, 10, 11, 14 of the default plan), checks each native frame inside
 * (CRC-8/SAE-J1850, reserved flags, counter = tick mod 16), runs the paper's B-dot law in
 * double precision exactly as the reference flight software does (flight/core/src/bdot.rs, the
 * step rules of flight/step/src/lib.rs), and answers every step with a DipoleCommand (port 8)
 * and a FlightStatus (port 12), with a FlightHeartbeat (port 15) once a simulated second, all
 * to the plant's address. It ends on the plant's Finished heartbeat.
 *
 *   bdot_obc [-d dev] [-a addr] [-p plant_addr] [-v 1|2] [-b bitrate] [-m m_max] [-w s] [-P] [-q]
 *
 * Build (libcsp built with its SocketCAN driver; Debian: libsocketcan-dev):
 *   gcc -O2 -ffp-contract=off -I LIBCSP/include bdot_obc.c LIBCSP/lib/libcsp.a \
 *       -l:libsocketcan.a -lpthread -lrt -lm -o bdot_obc
 * or `make LIBCSP=...` with the Makefile beside this file. -ffp-contract=off keeps the compiler
 * from fusing multiply-adds, so the law's doubles round as the reference's do and the plant's
 * truth.csv matches the reference's run bit for bit (scripts/vm-tests/t10_libcsp.sh).
 *
 * MIT licence, like the rest of the example code of the bench.
 */
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <csp/csp.h>
#include <csp/drivers/can_socketcan.h>

/* The CSP port plan (PROTOCOL.md, "CSP transport"): all at or below CSP_PORT_MAX_BIND (16),
 * or a stock libcsp never delivers them. Override with -DPORT_SYNC=... to follow another plan. */
#ifndef PORT_DIPOLE
#define PORT_DIPOLE 8
#endif
#ifndef PORT_SYNC
#define PORT_SYNC 9
#endif
#ifndef PORT_GYRO
#define PORT_GYRO 10
#endif
#ifndef PORT_MAG
#define PORT_MAG 11
#endif
#ifndef PORT_FLIGHT_STATUS
#define PORT_FLIGHT_STATUS 12
#endif
#ifndef PORT_PLANT_HEARTBEAT
#define PORT_PLANT_HEARTBEAT 14
#endif
#ifndef PORT_FLIGHT_HEARTBEAT
#define PORT_FLIGHT_HEARTBEAT 15
#endif

/* Native ids (the CRC-8 covers them) and the protocol's scales. */
#define ID_DIPOLE 0x010
#define ID_SYNC 0x020
#define ID_GYRO 0x030
#define ID_MAG 0x031
#define ID_FLIGHT_STATUS 0x100
#define ID_PLANT_HEARTBEAT 0x700
#define ID_FLIGHT_HEARTBEAT 0x701
#define PROTOCOL_VERSION 4

static const double TIME_LSB_S = 1e-4;
static const double FIELD_LSB_T = 2.0 * 1e-9;
static const double DIPOLE_LSB_AM2 = 1e-6;

/* Reference flight settings (PROTOCOL.md, "The reference control laws"). */
static const double MAX_SAMPLE_AGE_S = 0.25;
static const double MAX_GAP_S = 5.0;
static const double STEP_DEADLINE_S = 0.2;
static const double PEER_TIMEOUT_S = 10.0;

/* Fault bits (FlightStatus byte 3, heartbeats byte 3). */
#define FAULT_MAG_STALE 0x02
#define FAULT_SENSOR_INVALID 0x04
#define FAULT_FRAMES_REJECTED 0x08

/* ---- frames ---------------------------------------------------------------------------- */

/* CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the id as two bytes little-endian,
 * then bytes 1..7 of the frame. */
static uint8_t crc8(uint16_t id, const uint8_t *d) {
	uint8_t buf[9] = {(uint8_t)id, (uint8_t)(id >> 8)};
	memcpy(buf + 2, d + 1, 7);
	uint8_t crc = 0xFF;
	for (int i = 0; i < 9; i++) {
		crc ^= buf[i];
		for (int b = 0; b < 8; b++) crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x1D) : (uint8_t)(crc << 1);
	}
	return crc ^ 0xFF;
}

static int16_t get_i16(const uint8_t *d, int at) { return (int16_t)(d[at] | d[at + 1] << 8); }
static uint16_t get_u16(const uint8_t *d, int at) { return (uint16_t)(d[at] | d[at + 1] << 8); }
static void put_u16(uint8_t *d, int at, uint16_t v) { d[at] = (uint8_t)v; d[at + 1] = (uint8_t)(v >> 8); }

/* A frame's E2E checks: 8 bytes, the CRC, and none of the reserved flags (`reserved`, a mask
 * of byte 1's high nibble) set. */
static bool frame_ok(uint16_t id, const csp_packet_t *p, uint8_t reserved) {
	return p->length == 8 && p->data[0] == crc8(id, p->data) && (p->data[1] & reserved) == 0;
}

/* ---- the node's state -------------------------------------------------------------------- */

typedef struct {
	bool have;
	double t_s;     /* the time of the step in which it was taken */
	double v[3];
	bool saturated; /* any axis */
} held_t;

typedef struct {
	bool open;
	uint16_t tick;
	double t_s;
	bool gyro_follows, mag_follows, last;
	bool have_gyro, have_mag;
	double gyro[3], mag[3];
	bool gyro_fresh, mag_fresh, gyro_sat, mag_sat;
	double opened_wall;
} step_t;

typedef struct {
	/* B-dot state: the stored sample (t_prev, B_prev). */
	bool have_prev;
	double t_prev, b_prev[3];
	double m_max;
	/* Held sensor samples, the step in progress. */
	held_t gyro, mag;
	step_t step;
	/* Answers and bookkeeping. */
	double next_heartbeat_s;
	uint8_t hb_counter;
	uint32_t rejected;
	bool rejected_since_report;
	bool finished;
	double last_sync_wall;
	bool started;
	uint16_t plant_addr;
	bool quiet;
} node_t;

static double wall_s(void) {
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* ---- the law ----------------------------------------------------------------------------- */

typedef enum { LAW_OK, LAW_REJECTED } law_result_t;

/* The paper's single-axis B-dot (flight/core/src/bdot.rs, law "paper", no filter):
 * m_x = -m_max B'_x / |B'|, B' by finite differences of successive samples. The expressions
 * are the reference's, operation for operation, so the doubles round the same. */
static law_result_t bdot_update(node_t *n, double t_s, const double b[3], double *m_x) {
	*m_x = 0.0;
	if (!n->have_prev) {
		n->have_prev = true;
		n->t_prev = t_s;
		memcpy(n->b_prev, b, sizeof n->b_prev);
		return LAW_OK; /* first sample: m_x = 0 */
	}
	double dt = t_s - n->t_prev;
	if (dt <= 0.0) return LAW_REJECTED; /* keep the older sample */
	double bp[3];
	memcpy(bp, n->b_prev, sizeof bp);
	n->t_prev = t_s;
	memcpy(n->b_prev, b, sizeof n->b_prev);
	if (dt > MAX_GAP_S) return LAW_OK; /* a difference over a long gap is meaningless */
	double raw[3] = {(b[0] - bp[0]) / dt, (b[1] - bp[1]) / dt, (b[2] - bp[2]) / dt};
	if (!isfinite(raw[0]) || !isfinite(raw[1]) || !isfinite(raw[2])) return LAW_OK;
	double norm = sqrt(raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2]);
	double m = norm > 0.0 ? -n->m_max * raw[0] / norm : 0.0;
	/* The output guard: clipped to +-m_max, non-finite becomes 0. */
	if (!isfinite(m)) m = 0.0;
	*m_x = m > n->m_max ? n->m_max : (m < -n->m_max ? -n->m_max : m);
	return LAW_OK;
}

/* ---- sending ----------------------------------------------------------------------------- */

static void send_frame(node_t *n, uint16_t id, uint8_t port, uint8_t prio, uint8_t *d) {
	d[0] = crc8(id, d);
	csp_packet_t *p = csp_buffer_get(8);
	if (p == NULL) {
		fprintf(stderr, "bdot_obc: no CSP buffer for frame 0x%03X (dropped)\n", id);
		return;
	}
	memcpy(p->data, d, 8);
	p->length = 8;
	/* Connection-less, no CRC-32 (the CRC-8 inside covers the data), dport = sport. */
	csp_sendto(prio, n->plant_addr, port, port, CSP_O_NONE, p);
}

/* Answers the open step: the step rules of flight/step/src/lib.rs (finish_step) for B-dot
 * without a measure/actuate schedule. */
static void answer(node_t *n) {
	step_t *s = &n->step;
	double started = wall_s();
	double t = s->t_s;
	if (s->have_gyro && (s->gyro_fresh || !n->gyro.have)) {
		n->gyro = (held_t){true, t, {s->gyro[0], s->gyro[1], s->gyro[2]}, s->gyro_sat};
	}
	if (s->have_mag && (s->mag_fresh || !n->mag.have)) {
		n->mag = (held_t){true, t, {s->mag[0], s->mag[1], s->mag[2]}, s->mag_sat};
	}
	uint8_t faults = 0;
	double age = t - n->mag.t_s;
	bool stale = !n->mag.have || !(age >= -1e-9 && age <= MAX_SAMPLE_AGE_S + 1e-9);
	if (stale) faults |= FAULT_MAG_STALE;
	if ((n->gyro.have && n->gyro.saturated) || (n->mag.have && n->mag.saturated)) faults |= FAULT_SENSOR_INVALID;
	if (n->rejected_since_report) {
		faults |= FAULT_FRAMES_REJECTED;
		n->rejected_since_report = false;
	}
	bool valid = !stale;
	double m_x = 0.0;
	if (valid) {
		/* A Mag frame that repeats an old sample (fresh = 0): B' would be 0, the law is not
		 * run and its state stays. A step without a Mag frame feeds the held sample again. */
		bool held = s->have_mag && !s->mag_fresh;
		if (!held && bdot_update(n, t, n->mag.v, &m_x) == LAW_REJECTED) {
			valid = false;
			faults |= FAULT_SENSOR_INVALID;
		}
	}
	if (!valid) m_x = 0.0;

	uint8_t counter = s->tick & 0x0F;
	uint8_t d[8] = {0};
	/* DipoleCommand: tick echo, m_x in 1e-6 A m^2 (round half away from zero), enable. */
	double code = round(m_x / DIPOLE_LSB_AM2);
	int32_t c = valid ? (int32_t)code : 0;
	d[1] = counter | (valid ? 0x20 : 0);
	put_u16(d, 2, s->tick);
	memcpy(d + 4, (uint8_t[4]){(uint8_t)c, (uint8_t)(c >> 8), (uint8_t)(c >> 16), (uint8_t)(c >> 24)}, 4);
	send_frame(n, ID_DIPOLE, PORT_DIPOLE, CSP_PRIO_HIGH, d);

	/* FlightStatus: mode (2 Detumble, 1 Safe) | controller 1 (B-dot) << 4, faults, tick,
	 * compute time in us. */
	double us = round((wall_s() - started) * 1e6);
	memset(d, 0, sizeof d);
	d[1] = counter;
	d[2] = (uint8_t)((valid ? 2 : 1) | (1 << 4));
	d[3] = faults;
	put_u16(d, 4, s->tick);
	put_u16(d, 6, us > 65535 ? 65535 : (uint16_t)us);
	if (us > 65535) d[1] |= 0x10;
	send_frame(n, ID_FLIGHT_STATUS, PORT_FLIGHT_STATUS, CSP_PRIO_LOW, d);

	/* FlightHeartbeat: with the first answer, then once a simulated second. */
	if (t + 1e-9 >= n->next_heartbeat_s) {
		n->next_heartbeat_s = t + 1.0;
		memset(d, 0, sizeof d);
		d[1] = n->hb_counter;
		n->hb_counter = (n->hb_counter + 1) & 0x0F;
		d[2] = valid ? 1 : 5; /* Running or Safe */
		d[3] = faults;
		uint16_t rej = n->rejected > 0x0FFF ? 0x0FFF : (uint16_t)n->rejected;
		put_u16(d, 4, (uint16_t)(rej | PROTOCOL_VERSION << 12));
		put_u16(d, 6, s->tick);
		send_frame(n, ID_FLIGHT_HEARTBEAT, PORT_FLIGHT_HEARTBEAT, CSP_PRIO_NORM, d);
	}
	if (!n->quiet && s->tick % 100 == 0) {
		fprintf(stderr, "bdot_obc: tick %u t = %.1f s m_x = %.6f A m^2%s\n", s->tick, t, m_x,
				valid ? "" : " (safe)");
	}
	s->open = false;
}

static void reject(node_t *n, const char *what, const csp_packet_t *p) {
	n->rejected++;
	n->rejected_since_report = true;
	if (!n->quiet) fprintf(stderr, "bdot_obc: %s rejected (port %u, %u bytes)\n", what, p->id.dport, p->length);
}

/* One packet from the plant. */
static void take(node_t *n, const csp_packet_t *p) {
	const uint8_t *d = p->data;
	step_t *s = &n->step;
	switch (p->id.dport) {
	case PORT_SYNC: {
		if (!frame_ok(ID_SYNC, p, 0x80)) { reject(n, "Sync", p); return; }
		uint16_t tick = get_u16(d, 2);
		if ((d[1] & 0x0F) != (tick & 0x0F)) { reject(n, "Sync", p); return; }
		if (s->open) answer(n); /* the next Sync closes a step still waiting for its frames */
		uint32_t code = (uint32_t)d[4] | (uint32_t)d[5] << 8 | (uint32_t)d[6] << 16 | (uint32_t)d[7] << 24;
		*s = (step_t){.open = true, .tick = tick, .t_s = (double)code * TIME_LSB_S,
					  .gyro_follows = d[1] & 0x10, .mag_follows = d[1] & 0x20, .last = d[1] & 0x40,
					  .opened_wall = wall_s()};
		n->started = true;
		n->last_sync_wall = s->opened_wall;
		break;
	}
	case PORT_GYRO:
	case PORT_MAG: {
		bool mag = p->id.dport == PORT_MAG;
		if (!frame_ok(mag ? ID_MAG : ID_GYRO, p, 0)) { reject(n, mag ? "Mag" : "Gyro", p); return; }
		/* Only a frame of the open step (counter = its tick mod 16) belongs to it. */
		if (!s->open || (d[1] & 0x0F) != (s->tick & 0x0F)) return;
		double *v = mag ? s->mag : s->gyro;
		/* Gyro rates are not used by B-dot; kept for the saturation fault bit. */
		double lsb = mag ? FIELD_LSB_T : 0.002 * 3.14159265358979323846 / 180.0;
		for (int i = 0; i < 3; i++) v[i] = get_i16(d, 2 + 2 * i) * lsb;
		bool sat = d[1] & 0x70, fresh = d[1] & 0x80;
		if (mag) {
			s->have_mag = true, s->mag_fresh = fresh, s->mag_sat = sat;
		} else {
			s->have_gyro = true, s->gyro_fresh = fresh, s->gyro_sat = sat;
		}
		break;
	}
	case PORT_PLANT_HEARTBEAT:
		if (!frame_ok(ID_PLANT_HEARTBEAT, p, 0xF0) || d[2] > 5) { reject(n, "PlantHeartbeat", p); return; }
		if (d[2] == 3) { /* Finished */
			if (s->open) answer(n);
			n->finished = true;
		}
		break;
	default:
		break;
	}
	if (s->open && (!s->gyro_follows || s->have_gyro) && (!s->mag_follows || s->have_mag)) answer(n);
}

static void *router_task(void *arg) {
	(void)arg;
	for (;;) csp_route_work();
	return NULL;
}

static void usage(const char *p) {
	fprintf(stderr,
			"usage: %s [-d dev] [-a addr] [-p plant_addr] [-v 1|2] [-b bitrate] [-m m_max] [-w s] [-P] [-q]\n"
			"  -d dev         SocketCAN interface (default vcan0)\n"
			"  -a addr        our CSP address (default 1, the bench's flight computer)\n"
			"  -p plant_addr  the plant's CSP address (default 2)\n"
			"  -v 1|2         CSP version, as the plant's --transport csp1|csp2 (default 2)\n"
			"  -b bitrate     set the interface's bitrate first (default 0: leave it)\n"
			"  -m m_max       torquer limit, A m^2 (default 10, the reference's)\n"
			"  -w s           give up without a first Sync after s seconds (default 60)\n"
			"  -P             promiscuous CAN filter (needed only if the plant broadcasts)\n"
			"  -q             quiet\n",
			p);
}

int main(int argc, char **argv) {
	const char *dev = "vcan0";
	unsigned addr = 1, plant = 2, version = 2;
	int bitrate = 0, opt;
	double wait_start_s = 60.0;
	bool promisc = false;
	node_t n = {.m_max = 10.0, .next_heartbeat_s = -INFINITY};
	while ((opt = getopt(argc, argv, "d:a:p:v:b:m:w:Pqh")) != -1) {
		switch (opt) {
		case 'd': dev = optarg; break;
		case 'a': addr = strtoul(optarg, NULL, 0); break;
		case 'p': plant = strtoul(optarg, NULL, 0); break;
		case 'v': version = strtoul(optarg, NULL, 0); break;
		case 'b': bitrate = atoi(optarg); break;
		case 'm': n.m_max = strtod(optarg, NULL); break;
		case 'w': wait_start_s = strtod(optarg, NULL); break;
		case 'P': promisc = true; break;
		case 'q': n.quiet = true; break;
		default: usage(argv[0]); return 2;
		}
	}
	unsigned max_addr = version == 1 ? 31 : 16383;
	if ((version != 1 && version != 2) || addr >= max_addr || plant >= max_addr || addr == plant ||
		!(isfinite(n.m_max) && n.m_max > 0)) {
		fprintf(stderr, "bdot_obc: bad settings: version %u (1 or 2), addresses %u and %u (distinct, below %u), m_max %g (> 0)\n",
				version, addr, plant, max_addr, n.m_max);
		return 2;
	}
	if (version == 1) {
		fprintf(stderr, "bdot_obc: warning: libcsp from 7b6190b8 (May 2023) drops every multi-frame CFP 1 packet (libcsp#708): with -v 1 this node may receive nothing\n");
	}
	n.plant_addr = (uint16_t)plant;

	csp_conf.version = (uint8_t)version;
	csp_init();
	csp_iface_t *can = NULL;
	int r = csp_can_socketcan_open_and_add_interface(dev, CSP_IF_CAN_DEFAULT_NAME, addr, bitrate, promisc, &can);
	if (r != CSP_ERR_NONE) {
		fprintf(stderr, "bdot_obc: cannot open CAN interface '%s' (libcsp error %d)\n", dev, r);
		return 1;
	}
	can->is_default = 1; /* the plant is reached through CAN */
	pthread_t router;
	if (pthread_create(&router, NULL, router_task, NULL) != 0) {
		fprintf(stderr, "bdot_obc: cannot start the router thread: %s\n", strerror(errno));
		return 1;
	}

	/* One connection-less socket on the plant's four ports. csp_listen() creates its queue:
	 * without it csp_recvfrom() never returns a packet. */
	static csp_socket_t sock = {.opts = CSP_SO_CONN_LESS};
	const uint8_t ports[] = {PORT_SYNC, PORT_GYRO, PORT_MAG, PORT_PLANT_HEARTBEAT};
	for (size_t i = 0; i < sizeof ports; i++) {
		if (csp_bind(&sock, ports[i]) != CSP_ERR_NONE) {
			fprintf(stderr, "bdot_obc: cannot bind CSP port %u (above CSP_PORT_MAX_BIND %d, or in use)\n",
					ports[i], CSP_PORT_MAX_BIND);
			return 1;
		}
	}
	csp_listen(&sock, 10);
	fprintf(stderr, "bdot_obc: listening on %s as CSP %u node %u (plant %u), ports %u %u %u %u\n",
			dev, version, addr, plant, PORT_SYNC, PORT_GYRO, PORT_MAG, PORT_PLANT_HEARTBEAT);

	double begun = wall_s();
	while (!n.finished) {
		csp_packet_t *p = csp_recvfrom(&sock, n.step.open ? 20 : 200);
		if (p != NULL) {
			/* Only the plant's packets count; anything else on our ports is dropped. */
			if (p->id.src == plant) take(&n, p);
			csp_buffer_free(p);
		}
		double now = wall_s();
		if (n.step.open && now - n.step.opened_wall >= STEP_DEADLINE_S) answer(&n);
		if (!n.started && now - begun > wait_start_s) {
			fprintf(stderr, "bdot_obc: no Sync from the plant (CSP node %u) within %.0f s\n", plant, wait_start_s);
			return 1;
		}
		if (n.started && now - n.last_sync_wall > PEER_TIMEOUT_S) {
			fprintf(stderr, "bdot_obc: no Sync from the plant for %.0f s: giving up\n", PEER_TIMEOUT_S);
			return 1;
		}
	}
	fprintf(stderr, "bdot_obc: the plant finished; %u frames rejected\n", (unsigned)n.rejected);
	return 0;
}
