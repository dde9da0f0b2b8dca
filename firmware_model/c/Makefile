# C twin of firmware_model/: build, bit-exact vector test, shared library for ctypes, SIL node.
#
#   make -C firmware_model/c            all: runners, library, sil_node
#   make -C firmware_model/c test       build plain and -fsanitize=undefined,address, run every vector
#   make -C firmware_model/c lib        build/libtlfm_fw.so and its UBSan twin (for ctypes)
#   make -C firmware_model/c sil        build/sil_node (Linux SocketCAN)
#   make -C firmware_model/c warnings   every hand-written C file (and the generated codec) under the
#                                       strict warning set: host gcc, host clang, arm-none-eabi-gcc
#   make -C firmware_model/c misra      cppcheck's MISRA C:2012 addon over every hand-written file the
#                                       port uses (+ the generated codec), held to misra/deviations.txt
#   make -C firmware_model/c test-cm4   the vectors on an emulated Cortex-M4 (arm-none-eabi-gcc -O2,
#                                       QEMU mps2-an386, semihosting); test-cm0 (microbit), test-cm3
#                                       (mps2-an385), test-cm7 (mps2-an500), test-cm33 (mps2-an505)
#                                       the same on the other cores; test-cores all five
#   make -C firmware_model/c insn-cm4   the same runner timing fw_node_tick and fw_node_on_frame
#                                       on every vector under QEMU -icount shift=0 (`I` lines for
#                                       tools/port_report.py --cores); insn-cm0 ... insn-cm33
#   make -C firmware_model/c target     build/tlfm_fw_cm4.elf: the firmware image for QEMU mps2-an386
#                                       (SLCAN on UART0, SysTick 1 kHz; target/)
#   make -C firmware_model/c run-target PORT=5555   run it, SLCAN on tcp:127.0.0.1:PORT
#                                       (TARGET_DEFS=-DTARGET_WATCHDOG_TICKS=50u: a wider watchdog)
#   make -C firmware_model/c generated  regenerate generated/tlfm.{c,h} from dbc/tlfm.dbc with cantools
#                                       (generated/xcp_meas_fill.h: python -m tools.export_xcp_map)
#   make -C firmware_model/c clean
#
# Outputs go to build/ (git-ignored). BUILD=dir puts them elsewhere.

ifeq ($(origin CC),default)
CC := gcc
endif
BUILD ?= build
CANTOOLS ?= cantools

STD := -std=c99
# The strict warning set every C file here builds with (tools/port_report.py WARN_FLAGS, the
# same): no flag turns a warning off anywhere.
WARN := -Wall -Wextra -Wpedantic -Wconversion -Wsign-conversion -Wshadow -Wcast-qual \
	-Wstrict-prototypes -Wmissing-prototypes -Werror
CFLAGS ?= -O2 -g
SANFLAGS := -O1 -g -fsanitize=undefined,address -fno-sanitize-recover=all -fno-omit-frame-pointer
ALL_CFLAGS = $(STD) $(WARN) $(CFLAGS)

# The firmware proper (what is ported) and the DBC codec cantools generated.
FW_SRC := q15.c smc_q15.c e2e_p2.c xcp_key.c xcp.c fw.c fw_node.c generated/tlfm.c
FW_HDR := q15.h smc_q15.h e2e_p2.h xcp_key.h xcp_map.h xcp.h fw.h fw_node.h generated/tlfm.h \
	generated/xcp_meas_fill.h smc_gains_paper.h
# The test harnesses' side of the rig's lock-step protocol (sil_node, the image, the tests).
RIG_SRC := rig_link.c
RIG_HDR := rig_link.h
VECTORS := $(sort $(wildcard vectors/*.txt))

# Cortex-M4: the port's compiler and flags, run under QEMU with semihosting.
ARM_CC ?= arm-none-eabi-gcc
QEMU_ARM ?= qemu-system-arm
ARM_OPT := -mthumb -O2 -ffunction-sections -fdata-sections
ARM_FLAGS := -mcpu=cortex-m4 $(ARM_OPT)
QEMU_ARGS := -nographic -monitor none -serial none
# The five cores of the vector runner: -mcpu, the QEMU board, its memory map (target/board/).
# CORES_INSN have SSAT (and the M4, M7, M33 QADD16): their runner is built a second time with
# -DQ15_PORTABLE (q15.h), so both paths of the primitives meet the vectors on those cores.
CORES := cm0 cm3 cm4 cm7 cm33
CORES_INSN := cm3 cm4 cm7 cm33
CPU_cm0 := cortex-m0
CPU_cm3 := cortex-m3
CPU_cm4 := cortex-m4
CPU_cm7 := cortex-m7
CPU_cm33 := cortex-m33
BOARD_cm0 := microbit
BOARD_cm3 := mps2-an385
BOARD_cm4 := mps2-an386
BOARD_cm7 := mps2-an500
BOARD_cm33 := mps2-an505
MEMMAP_cm0 := microbit
MEMMAP_cm3 := mps2
MEMMAP_cm4 := mps2
MEMMAP_cm7 := mps2
MEMMAP_cm33 := an505
RUNNER_SRC := target/cm4_vectors.c target/startup.c test/vector_runner.c
RUNNER_LD := target/runner.ld $(wildcard target/board/*.ld)
# The timing runner (insn-cmX): the runner with -DVECTOR_RUNNER_INSN and its counter.
INSN_SRC := target/insn_counter.c test/insn_measure.c
INSN_HDR := target/insn_counter.h target/cm4.h test/insn_measure.h
comma := ,
empty :=
space := $(empty) $(empty)
# The firmware image: the unchanged firmware plus target/ (startup, vector table, UART, SLCAN,
# SysTick profile); no C library, no heap, no semihosting.
TARGET_SRC := target/cm4_vectors.c target/startup.c target/main.c target/uart_cmsdk.c \
	target/slcan.c target/profile.c
TARGET_HDR := target/cm4.h target/uart_cmsdk.h target/slcan.h target/profile.h
TARGET_LD := target/an386.ld
TARGET_ELF := $(BUILD)/tlfm_fw_cm4.elf
TARGET_DEFS ?=
PORT ?= 5555
RUN_TARGET_ARGS = -machine mps2-an386 -nographic -monitor none -kernel $(TARGET_ELF) \
	-serial tcp:127.0.0.1:$(PORT),server,nowait,nodelay
# `make warnings`: each file compiled on its own (-c, -O2: some warnings need the optimiser's
# data flow). PORT_C builds on the host and for the M4; HOST_ONLY_C uses Linux (SocketCAN,
# clock_gettime); TARGET_SRC is the M4's (inline asm): clang builds it for the M4 too.
CLANG ?= clang
PLANT_C := ../../rig/plant/c
OFFLINE_C := ../../rig/offline/c
PORT_C := $(FW_SRC) $(RIG_SRC) test/vector_runner.c test/abi.c \
	$(PLANT_C)/physics.c $(PLANT_C)/sensors.c $(OFFLINE_C)/batch_q15.c \
	$(OFFLINE_C)/fault_lane.c $(OFFLINE_C)/mt19937.c $(OFFLINE_C)/plant_node.c \
	$(OFFLINE_C)/sil_batch.c
HOST_ONLY_C := sil_node.c $(OFFLINE_C)/bench_bare.c $(OFFLINE_C)/bench_fault_lane.c
WARN_INC := -I. -I$(PLANT_C)
# newlib's headers for clang's Arm build of the timing runner (it uses stdio): Debian's path.
ARM_INC ?= /usr/lib/arm-none-eabi/include
# `make misra`: one cppcheck run over the whole port (its cross-file rules, 2.x, 5.x and 8.x, see
# every file), the M4's 32-bit int; tools/misra_check.py holds it to the register both ways.
CPPCHECK ?= cppcheck
PYTHON ?= python3
MISRA_SRC := q15.c smc_q15.c e2e_p2.c xcp_key.c xcp.c fw.c fw_node.c rig_link.c sil_node.c $(TARGET_SRC) target/insn_counter.c test/insn_measure.c generated/tlfm.c
MISRA_FLAGS := --addon=misra/misra.json --std=c99 --platform=unix32 -q
MISRA_REGISTER := misra/deviations.txt
SEMIHOST_ARGS = arg=vector_runner$(subst $(space),,$(foreach v,$(VECTORS),$(comma)arg=$(v)))

PHONY_CORES := $(addprefix test-,$(CORES)) test-cores $(addprefix insn-,$(CORES))
.PHONY: all lib test $(PHONY_CORES) sil target run-target warnings misra generated clean

all: $(BUILD)/vector_runner $(BUILD)/vector_runner_san lib $(BUILD)/sil_node

lib: $(BUILD)/libtlfm_fw.so $(BUILD)/libtlfm_fw_ubsan.so

sil: $(BUILD)/sil_node

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/vector_runner: test/vector_runner.c $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -o $@ test/vector_runner.c $(FW_SRC)

$(BUILD)/vector_runner_san: test/vector_runner.c $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(CC) $(STD) $(WARN) $(SANFLAGS) -o $@ test/vector_runner.c $(FW_SRC)

$(BUILD)/libtlfm_fw.so: test/abi.c $(FW_SRC) $(FW_HDR) $(RIG_SRC) $(RIG_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -shared -o $@ test/abi.c $(FW_SRC) $(RIG_SRC)

# The same under UBSan, reporting on stderr and going on (ctypes tests read the report).
$(BUILD)/libtlfm_fw_ubsan.so: test/abi.c $(FW_SRC) $(FW_HDR) $(RIG_SRC) $(RIG_HDR) | $(BUILD)
	$(CC) $(STD) $(WARN) -O1 -g -fsanitize=undefined -fno-omit-frame-pointer -fPIC -shared \
		-o $@ test/abi.c $(FW_SRC) $(RIG_SRC)

$(BUILD)/sil_node: sil_node.c $(FW_SRC) $(FW_HDR) $(RIG_SRC) $(RIG_HDR) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -o $@ sil_node.c $(FW_SRC) $(RIG_SRC)

test: $(BUILD)/vector_runner $(BUILD)/vector_runner_san
	@echo "== vectors, plain build ($(CFLAGS))"
	$(BUILD)/vector_runner $(VECTORS)
	@echo "== vectors, -fsanitize=undefined,address"
	UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 ASAN_OPTIONS=detect_leaks=1 \
		$(BUILD)/vector_runner_san $(VECTORS)

# The runner on each core: the image's vector table and reset handler (target/cm4_vectors.c,
# target/startup.c, which copies .data and branches to newlib's crt0 _start), the board's memory
# map (target/board/<board>.ld, sections in target/runner.ld); newlib rdimon semihosting.
RUNNER_LINK = $(ARM_CC) $(STD) $(WARN) -mcpu=$(CPU_$*) $(ARM_OPT) --specs=rdimon.specs \
	-DSTARTUP_NEWLIB -Wl,--gc-sections -Ltarget -T target/board/$(MEMMAP_$*).ld

$(BUILD)/vector_runner_%.elf: $(RUNNER_SRC) $(RUNNER_LD) $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(RUNNER_LINK) -Wl,-Map,$(@:.elf=.map) -o $@ $(RUNNER_SRC) $(FW_SRC)

$(BUILD)/vector_runner_%_portable.elf: $(RUNNER_SRC) $(RUNNER_LD) $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(RUNNER_LINK) -DQ15_PORTABLE -o $@ $(RUNNER_SRC) $(FW_SRC)

$(BUILD)/insn_runner_%.elf: $(RUNNER_SRC) $(RUNNER_LD) $(INSN_SRC) $(INSN_HDR) $(FW_SRC) $(FW_HDR) | $(BUILD)
	$(RUNNER_LINK) -DVECTOR_RUNNER_INSN -o $@ $(RUNNER_SRC) $(INSN_SRC) $(FW_SRC)

target: $(TARGET_ELF)

$(TARGET_ELF): $(TARGET_SRC) $(TARGET_HDR) $(TARGET_LD) $(FW_SRC) $(FW_HDR) $(RIG_SRC) $(RIG_HDR) | $(BUILD)
	$(ARM_CC) $(STD) $(WARN) $(ARM_FLAGS) $(TARGET_DEFS) -g -nostdlib -Wl,--gc-sections -T $(TARGET_LD) \
		-Wl,-Map,$(BUILD)/tlfm_fw_cm4.map -o $@ $(TARGET_SRC) $(FW_SRC) $(RIG_SRC) -lgcc

run-target: $(TARGET_ELF)
	$(QEMU_ARM) $(RUN_TARGET_ARGS)

# test-cmX: the runner on core X's board; on CORES_INSN again with the portable primitives.
RUN_VECTORS = $(QEMU_ARM) -M $(BOARD_$*) $(QEMU_ARGS) -semihosting-config \
	enable=on,target=native,$(SEMIHOST_ARGS) -kernel

$(addprefix test-,$(CORES)): test-%: $(BUILD)/vector_runner_%.elf
	@echo "== vectors on $(CPU_$*) ($(ARM_CC) -mcpu=$(CPU_$*) $(ARM_OPT); $(QEMU_ARM) $(BOARD_$*))"
	$(RUN_VECTORS) $<
	$(if $(filter $*,$(CORES_INSN)),@echo "== the same with the portable C primitives: -DQ15_PORTABLE")
	$(if $(filter $*,$(CORES_INSN)),$(RUN_VECTORS) $(BUILD)/vector_runner_$*_portable.elf)

$(addprefix test-,$(CORES_INSN)): test-%: $(BUILD)/vector_runner_%_portable.elf

test-cores: $(addprefix test-,$(CORES))

# insn-cmX: the timing runner on core X's board, one guest instruction per virtual ns.
$(addprefix insn-,$(CORES)): insn-%: $(BUILD)/insn_runner_%.elf
	@echo "== instructions on $(CPU_$*) ($(QEMU_ARM) $(BOARD_$*) -icount shift=0)"
	$(QEMU_ARM) -M $(BOARD_$*) -icount shift=0 $(QEMU_ARGS) -semihosting-config \
		enable=on,target=native,$(SEMIHOST_ARGS) -kernel $<

# Per core: arm-none-eabi-gcc over PORT_C and target/ (startup.c also as the runner's,
# -DSTARTUP_NEWLIB), clang --target=arm-none-eabi over target/ (main.c includes the firmware's
# headers, q15.h's instruction path among them); CORES_INSN once more with -DQ15_PORTABLE.
warnings:
	@echo "== strict warnings: $(CC), $(CLANG) (host); $(ARM_CC), $(CLANG) (Arm) for $(CORES)"
	@set -e; for f in $(PORT_C) $(HOST_ONLY_C); do \
		$(CC) $(STD) $(WARN) -O2 $(WARN_INC) -c $$f -o /dev/null; \
		$(CLANG) $(STD) $(WARN) -O2 $(WARN_INC) -c $$f -o /dev/null; \
	done
	@set -e; for c in $(foreach c,$(CORES),$(CPU_$c)) \
			$(foreach c,$(CORES_INSN),$(CPU_$c):-DQ15_PORTABLE); do \
		flags="-mcpu=$${c%%:*} $(ARM_OPT) $$(echo $$c | sed -n 's/^[^:]*://p')"; \
		for f in $(TARGET_SRC); do \
			$(CLANG) $(STD) $(WARN) --target=arm-none-eabi -ffreestanding $$flags $(WARN_INC) \
				-c $$f -o /dev/null; \
		done; \
		$(CLANG) $(STD) $(WARN) --target=arm-none-eabi -ffreestanding $$flags -DSTARTUP_NEWLIB \
			-c target/startup.c -o /dev/null; \
		for f in $(PORT_C) $(TARGET_SRC); do \
			$(ARM_CC) $(STD) $(WARN) $$flags $(WARN_INC) -c $$f -o /dev/null; \
		done; \
		$(ARM_CC) $(STD) $(WARN) $$flags -DSTARTUP_NEWLIB -c target/startup.c -o /dev/null; \
		for f in $(INSN_SRC) test/vector_runner.c; do \
			$(ARM_CC) $(STD) $(WARN) $$flags -DVECTOR_RUNNER_INSN -c $$f -o /dev/null; \
			$(CLANG) $(STD) $(WARN) --target=arm-none-eabi $$flags -DVECTOR_RUNNER_INSN \
				-isystem $(ARM_INC) -c $$f -o /dev/null; \
		done; \
	done
	@echo "no warning: $(words $(PORT_C) $(HOST_ONLY_C)) files under $(CC) and $(CLANG);" \
		"for each of $(words $(CORES)) cores (and $(words $(CORES_INSN)) with -DQ15_PORTABLE):" \
		"$(words $(TARGET_SRC) x) under $(CLANG) --target=arm-none-eabi," \
		"$(words $(PORT_C) $(TARGET_SRC) x) under $(ARM_CC);" \
		"the timing runner's $(words $(INSN_SRC) x) (-DVECTOR_RUNNER_INSN) under both"

misra:
	@echo "== MISRA C:2012 ($(CPPCHECK) misra addon, $(MISRA_REGISTER))"
	$(PYTHON) ../../tools/misra_check.py $(MISRA_REGISTER) -- $(CPPCHECK) $(MISRA_FLAGS) $(MISRA_SRC)

# The committed generated/ must be byte-identical to this (date line aside, see
# tests/firmware_model/test_c_generated.py).
generated:
	$(CANTOOLS) generate_c_source ../../dbc/tlfm.dbc --database-name tlfm \
		--no-floating-point-numbers --node FW -o generated

clean:
	rm -rf $(BUILD)
