# The C batch backend of rig/offline/batch.py: the C twin (firmware_model/c) against the C
# plant (rig/plant/c), N instances tick-major; and the bare C loop that is its yardstick.
# The bus fault model in C (fault_lane.c, mt19937.c: rig/hil/fault_model.py, bit-exact) and
# its speed check.
#
#   make -C rig/offline/c          build/libtlfm_batch.so (ctypes) and build/bench_bare
#                                  build/libtlfm_fault_lane.so (ctypes), build/bench_fault_lane
#                                  and build/libtlfm_fault_lane_ubsan.so (the tests' build)
#                                  build/libtlfm_sil.so (ctypes: the SIL batch, the whole node,
#                                  the frames and the faults)
#   make -C rig/offline/c clean
#
# -ffp-contract=off is what makes the doubles bit-identical to numpy's: without it gcc fuses
# a * b + c into an FMA wherever the target has one (-march=native), one rounding instead of
# two, and the states drift by an ulp. Never add -ffast-math. Outputs go to build/ (BUILD=dir
# puts them elsewhere; rig.offline.c_batch builds into its cache that way).

ifeq ($(origin CC),default)
CC := gcc
endif
BUILD ?= build

FW := ../../../firmware_model/c
PLANT := ../../plant/c
STD := -std=c99
WARN := -Wall -Wextra -Wpedantic -Wconversion -Wsign-conversion -Wshadow -Wcast-qual \
	-Wstrict-prototypes -Wmissing-prototypes -Werror
CFLAGS ?= -O2 -g
FPFLAGS := -ffp-contract=off -fno-fast-math
UBSAN := -fsanitize=undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
ALL_CFLAGS = $(STD) $(WARN) $(CFLAGS) $(FPFLAGS)

SRC := batch_q15.c $(PLANT)/physics.c $(PLANT)/sensors.c $(FW)/q15.c $(FW)/smc_q15.c
HDR := batch_q15.h $(PLANT)/physics.h $(PLANT)/sensors.h $(FW)/q15.h $(FW)/smc_q15.h
LANE_SRC := fault_lane.c mt19937.c
LANE_HDR := fault_lane.h mt19937.h

# The SIL batch: the plant node twin, the whole firmware node (codec, E2E, supervisor, the
# XCP slave it carries), the lanes.
SIL_SRC := sil_batch.c plant_node.c $(LANE_SRC) $(PLANT)/physics.c $(PLANT)/sensors.c $(FW)/q15.c \
	$(FW)/smc_q15.c $(FW)/e2e_p2.c $(FW)/fw.c $(FW)/fw_node.c $(FW)/xcp.c $(FW)/xcp_key.c \
	$(FW)/generated/tlfm.c
SIL_HDR := sil_batch.h plant_node.h $(LANE_HDR) $(PLANT)/physics.h $(PLANT)/sensors.h $(FW)/q15.h \
	$(FW)/smc_q15.h $(FW)/e2e_p2.h $(FW)/fw.h $(FW)/fw_node.h $(FW)/xcp.h $(FW)/xcp_key.h \
	$(FW)/xcp_map.h $(FW)/generated/tlfm.h $(FW)/generated/xcp_meas_fill.h

.PHONY: all clean

all: $(BUILD)/libtlfm_batch.so $(BUILD)/bench_bare $(BUILD)/libtlfm_fault_lane.so \
	$(BUILD)/bench_fault_lane $(BUILD)/libtlfm_fault_lane_ubsan.so $(BUILD)/libtlfm_sil.so

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/libtlfm_batch.so: $(SRC) $(HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -shared -o $@ $(SRC) -lm

$(BUILD)/libtlfm_sil.so: $(SIL_SRC) $(SIL_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -shared -o $@ $(SIL_SRC) -lm

$(BUILD)/bench_bare: bench_bare.c $(SRC) $(HDR) $(FW)/smc_gains_paper.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -o $@ bench_bare.c $(filter-out batch_q15.c,$(SRC)) -lm

$(BUILD)/libtlfm_fault_lane.so: $(LANE_SRC) $(LANE_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -shared -o $@ $(LANE_SRC) -lm

$(BUILD)/libtlfm_fault_lane_ubsan.so: $(LANE_SRC) $(LANE_HDR) | $(BUILD)
	$(CC) $(STD) $(WARN) -O1 -g $(FPFLAGS) $(UBSAN) -fPIC -shared -o $@ $(LANE_SRC) -lm

$(BUILD)/bench_fault_lane: bench_fault_lane.c $(LANE_SRC) $(LANE_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -o $@ bench_fault_lane.c $(LANE_SRC) -lm

clean:
	rm -rf $(BUILD)
