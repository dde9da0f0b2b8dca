/**
 * @file startup.c
 * @brief Reset handler of the target image: .data from flash to RAM, .bss zeroed, main.
 *
 * The symbols come from an386.ld. No C library: the copy loops are written
 * out (and marked so the compiler does not turn them into memcpy/memset
 * calls, which this image does not link).
 */
#include <stdint.h>

extern uint32_t __data_load;
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start;
extern uint32_t __bss_end;

int main(void);
void Reset_Handler(void);

__attribute__((noreturn, optimize("no-tree-loop-distribute-patterns"))) void Reset_Handler(void)
{
    const uint32_t *src = &__data_load;
    uint32_t *dst = &__data_start;

    while (dst < &__data_end) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start; dst < &__bss_end; dst++) {
        *dst = 0u;
    }
    (void)main();
    for (;;) {
    }
}
