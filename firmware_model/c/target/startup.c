/**
 * @file startup.c
 * @brief Reset handler of the target image: .data from flash to RAM, .bss zeroed, main.
 *
 * The symbols come from an386.ld. No C library: the copy loops are written
 * out, and they store through volatile pointers so that no compiler turns
 * them into memcpy/memset calls, which this image does not link (gcc's
 * optimize("no-tree-loop-distribute-patterns") would do it for gcc only;
 * clang has no such attribute). A dozen words at reset: the cost is nil.
 */
#include <stdint.h>

extern uint32_t __data_load;
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start;
extern uint32_t __bss_end;

int main(void);
void Reset_Handler(void);

__attribute__((noreturn)) void Reset_Handler(void)
{
    const uint32_t *src = &__data_load;
    volatile uint32_t *dst = &__data_start;

    while (dst < &__data_end) {
        *dst = *src;
        dst++;
        src++;
    }
    dst = &__bss_start;
    while (dst < &__bss_end) {
        *dst = 0u;
        dst++;
    }
    (void)main();
    for (;;) {
    }
}
