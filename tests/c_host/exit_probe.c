/* A shared library that registers an exit handler when it is loaded, as the C++ runtime does for the
 * destructors of a library's static objects (scipy's _uarray keeps Python objects in such statics),
 * and reports at exit whether the process's Python interpreter is still initialised.  Used by
 * tests/test_c_host.py: in a Python process the interpreter is finalised before exit() runs the
 * handlers, and an FMU in a host that is not Python must give the same order.
 *
 * build: gcc -shared -fPIC -O2 -Wall -o exit_probe.so exit_probe.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

static void report(void)
{
    int (*isInitialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    printf("exit_probe: Python %s\n", !isInitialized ? "absent" : isInitialized() ? "initialized" : "finalized");
    fflush(stdout);
}

__attribute__((constructor)) static void registerReport(void)
{
    atexit(report);
}
