/* A small FMI 2.0 co-simulation host in plain C (no Python in it), used by tests/test_c_host.py.
 *
 * usage: fmi2_host FMU_DIR MODEL_IDENTIFIER GUID COMMAND...
 *   FMU_DIR  an extracted FMU (binaries/linux64/MODEL_IDENTIFIER.so, resources/)
 * commands, run in order:
 *   set VR VALUE     fmi2SetReal of one value reference
 *   seti VR VALUE    fmi2SetInteger
 *   init             fmi2SetupExperiment(start 0), fmi2EnterInitializationMode, fmi2ExitInitializationMode
 *   step H           fmi2DoStep(t, H), then t += H
 *   get VR...        fmi2GetReal, printed as "get t=<t> <vr>=<value> ..." with %.17g (round trip exact)
 *
 * Every log message is printed as "log <instance> <status> <category>: <message>".  A call that
 * returns a status other than fmi2OK prints "status <function> <status>"; fmi2Error or fmi2Fatal
 * ends the run with exit code 1.  fmi2Instantiate returning NULL prints
 * "fmi2Instantiate returned NULL" and exits with 3.  A complete run ends with fmi2Terminate,
 * fmi2FreeInstance and the line "done".
 *
 * build: gcc -O2 -Wall -o fmi2_host fmi2_host.c -ldl
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Boolean;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, double, double, fmi2Boolean, double);
typedef fmi2Status (*Simple)(fmi2Component);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
typedef fmi2Status (*SetInteger)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*DoStep)(fmi2Component, double, double, fmi2Boolean);
typedef void (*FreeInstance)(fmi2Component);

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, message);
    printf("log %s %d %s: ", instance ? instance : "", (int)status, category ? category : "");
    vprintf(message, ap);
    putchar('\n');
    fflush(stdout);
    va_end(ap);
}

static void *symbol(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "the FMU binary does not export %s\n", name);
        exit(2);
    }
    return f;
}

/* prints a non-OK status; 1 if the run must stop (fmi2Error, fmi2Fatal) */
static int check(const char *function, fmi2Status status)
{
    if (status != fmi2OK) printf("status %s %d\n", function, (int)status);
    fflush(stdout);
    return status >= fmi2Error;
}

static int need(int argc, int i, int n, const char *command)
{
    if (i + n >= argc) {
        fprintf(stderr, "command %s needs %d argument(s)\n", command, n);
        exit(2);
    }
    return 1;
}

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_IDENTIFIER GUID COMMAND...\n", argv[0]);
        return 2;
    }
    char dir[PATH_MAX], binary[PATH_MAX + 256], resources[PATH_MAX + 32];
    if (!realpath(argv[1], dir)) {
        fprintf(stderr, "no FMU directory %s\n", argv[1]);
        return 2;
    }
    snprintf(binary, sizeof binary, "%s/binaries/linux64/%s.so", dir, argv[2]);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);

    void *lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 2;
    }
    Instantiate instantiate = (Instantiate)symbol(lib, "fmi2Instantiate");
    SetupExperiment setup = (SetupExperiment)symbol(lib, "fmi2SetupExperiment");
    Simple enter = (Simple)symbol(lib, "fmi2EnterInitializationMode");
    Simple exitInit = (Simple)symbol(lib, "fmi2ExitInitializationMode");
    Simple terminate = (Simple)symbol(lib, "fmi2Terminate");
    SetReal setReal = (SetReal)symbol(lib, "fmi2SetReal");
    SetInteger setInteger = (SetInteger)symbol(lib, "fmi2SetInteger");
    GetReal getReal = (GetReal)symbol(lib, "fmi2GetReal");
    DoStep doStep = (DoStep)symbol(lib, "fmi2DoStep");
    FreeInstance freeInstance = (FreeInstance)symbol(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate(argv[2], 1 /* fmi2CoSimulation */, argv[3], resources, &callbacks, 0, 0);
    if (!c) {
        printf("fmi2Instantiate returned NULL\n");
        return 3;
    }
    double t = 0.0;
    for (int i = 4; i < argc; i++) {
        const char *cmd = argv[i];
        if (strcmp(cmd, "set") == 0 && need(argc, i, 2, cmd)) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            double value = strtod(argv[i + 2], NULL);
            i += 2;
            if (check("fmi2SetReal", setReal(c, &vr, 1, &value))) return 1;
        } else if (strcmp(cmd, "seti") == 0 && need(argc, i, 2, cmd)) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            int value = (int)strtol(argv[i + 2], NULL, 10);
            i += 2;
            if (check("fmi2SetInteger", setInteger(c, &vr, 1, &value))) return 1;
        } else if (strcmp(cmd, "init") == 0) {
            if (check("fmi2SetupExperiment", setup(c, 0, 0.0, 0.0, 0, 0.0))) return 1;
            if (check("fmi2EnterInitializationMode", enter(c))) return 1;
            if (check("fmi2ExitInitializationMode", exitInit(c))) return 1;
        } else if (strcmp(cmd, "step") == 0 && need(argc, i, 1, cmd)) {
            double h = strtod(argv[++i], NULL);
            if (check("fmi2DoStep", doStep(c, t, h, 1))) return 1;
            t += h;
        } else if (strcmp(cmd, "get") == 0) {
            printf("get t=%.17g", t);
            while (i + 1 < argc && argv[i + 1][0] >= '0' && argv[i + 1][0] <= '9') {
                fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
                double value;
                fmi2Status st = getReal(c, &vr, 1, &value);
                if (st >= fmi2Error) {
                    putchar('\n');
                    check("fmi2GetReal", st);
                    return 1;
                }
                printf(" %u=%.17g", vr, value);
            }
            putchar('\n');
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 2;
        }
    }
    if (check("fmi2Terminate", terminate(c))) return 1;
    freeInstance(c);
    printf("done\n");
    return 0;
}
