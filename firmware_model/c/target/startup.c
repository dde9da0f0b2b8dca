/**
 * @file startup.c
 * @brief Reset handler of the target image: .data from flash to RAM, .bss zeroed, main.
 *
 * The symbols come from an386.ld. No C library: the copy loops are written
 * out, and they store through volatile pointers so that no compiler turns
 * them into memcpy/memset calls, which this image does not link (gcc's
 * optimize("no-tree-loop-distribute-patterns") would do it for gcc only;
 * clang has no such attribute). A dozen words at reset: the cost is nil.
 *
 * The same reset handler starts the golden-vector runner on every core (`make test-cm0`
 * ... `test-cm33`, linker script runner.ld): built with -DSTARTUP_NEWLIB it copies .data
 * and then branches to newlib's crt0 `_start` instead of calling main, and crt0 zeroes
 * .bss, sets up semihosting, argv and the stack, and calls main(argc, argv).
 */
#include <stdint.h>

extern uint32_t __data_load;
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start;
extern uint32_t __bss_end;

#ifdef STARTUP_NEWLIB
void _start(void); /* newlib crt0: .bss, semihosting, argv, main, exit */
#else
int main(void);
#endif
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
#ifdef STARTUP_NEWLIB
    _start();
#else
    (void)main();
#endif
    for (;;) {
    }
}
