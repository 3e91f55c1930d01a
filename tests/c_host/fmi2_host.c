/* A small FMI 2.0 co-simulation host in plain C (no Python in it), used by tests/test_c_host.py.
 *
 * usage: fmi2_host COMMAND...
 * commands, run in order on the current instance:
 *   load FMU_DIR MODEL_IDENTIFIER GUID
 *                    dlopen FMU_DIR/binaries/linux64/MODEL_IDENTIFIER.so (FMU_DIR: an extracted FMU)
 *                    and fmi2Instantiate it as instance "<MODEL_IDENTIFIER>_<n>" (n = 0, 1, ...);
 *                    it becomes the current instance
 *   use N            make instance N the current one
 *   set VR VALUE     fmi2SetReal of one value reference
 *   seti VR VALUE    fmi2SetInteger
 *   sets VR STRING   fmi2SetString
 *   init             fmi2SetupExperiment(start 0), fmi2EnterInitializationMode, fmi2ExitInitializationMode
 *   step H           fmi2DoStep(t, H), then t += H (each instance has its own t)
 *   get VR...        fmi2GetReal, printed as "get <n> t=<t> <vr>=<value> ..." with %.17g (exact round trip)
 *   exit             print "exit" and call exit(0) at once: no fmi2Terminate, no fmi2FreeInstance (a host
 *                    that quits with live instances)
 *
 * Instances are created with loggingOn = fmi2False, or fmi2True if the environment variable
 * FMI2_HOST_LOGGING_ON is 1.  Every log message is printed as "log <instance> <status> <category>: <message>".  A call that
 * returns a status other than fmi2OK prints "status <function> <status>"; fmi2Error or fmi2Fatal
 * ends the run with exit code 1.  fmi2Instantiate returning NULL prints
 * "fmi2Instantiate returned NULL" and exits with 3.  A complete run ends with fmi2Terminate and
 * fmi2FreeInstance of every instance (last first) and the line "done".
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

typedef struct {
    fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
    fmi2Status (*setupExperiment)(fmi2Component, fmi2Boolean, double, double, fmi2Boolean, double);
    fmi2Status (*enterInitializationMode)(fmi2Component);
    fmi2Status (*exitInitializationMode)(fmi2Component);
    fmi2Status (*terminate)(fmi2Component);
    fmi2Status (*setReal)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
    fmi2Status (*setInteger)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
    fmi2Status (*setString)(fmi2Component, const fmi2ValueReference *, size_t, const char *const *);
    fmi2Status (*getReal)(fmi2Component, const fmi2ValueReference *, size_t, double *);
    fmi2Status (*doStep)(fmi2Component, double, double, fmi2Boolean);
    void (*freeInstance)(fmi2Component);
    fmi2Component component;
    double time;
    char name[256];
} Instance;

#define MAX_INSTANCES 16
static Instance instances[MAX_INSTANCES];
static int nInstances = 0;
static fmi2CallbackFunctions callbacks;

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

static void need(int argc, int i, int n, const char *command)
{
    if (i + n >= argc) {
        fprintf(stderr, "command %s needs %d argument(s)\n", command, n);
        exit(2);
    }
}

static int load(const char *fmuDir, const char *modelIdentifier, const char *guid)
{
    if (nInstances == MAX_INSTANCES) {
        fprintf(stderr, "at most %d instances\n", MAX_INSTANCES);
        exit(2);
    }
    char dir[PATH_MAX], binary[PATH_MAX + 256], resources[PATH_MAX + 32];
    if (!realpath(fmuDir, dir)) {
        fprintf(stderr, "no FMU directory %s\n", fmuDir);
        exit(2);
    }
    snprintf(binary, sizeof binary, "%s/binaries/linux64/%s.so", dir, modelIdentifier);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        exit(2);
    }
    Instance *in = &instances[nInstances];
    in->instantiate = symbol(lib, "fmi2Instantiate");
    in->setupExperiment = symbol(lib, "fmi2SetupExperiment");
    in->enterInitializationMode = symbol(lib, "fmi2EnterInitializationMode");
    in->exitInitializationMode = symbol(lib, "fmi2ExitInitializationMode");
    in->terminate = symbol(lib, "fmi2Terminate");
    in->setReal = symbol(lib, "fmi2SetReal");
    in->setInteger = symbol(lib, "fmi2SetInteger");
    in->setString = symbol(lib, "fmi2SetString");
    in->getReal = symbol(lib, "fmi2GetReal");
    in->doStep = symbol(lib, "fmi2DoStep");
    in->freeInstance = symbol(lib, "fmi2FreeInstance");
    snprintf(in->name, sizeof in->name, "%s_%d", modelIdentifier, nInstances);
    in->time = 0.0;
    const char *loggingOn = getenv("FMI2_HOST_LOGGING_ON");
    in->component = in->instantiate(in->name, 1 /* fmi2CoSimulation */, guid, resources, &callbacks, 0,
                                    loggingOn && strcmp(loggingOn, "1") == 0);
    if (!in->component) {
        printf("fmi2Instantiate returned NULL\n");
        exit(3);
    }
    return nInstances++;
}

int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    callbacks = cb;
    Instance *in = NULL;
    int current = -1;
    for (int i = 1; i < argc; i++) {
        const char *cmd = argv[i];
        if (strcmp(cmd, "load") == 0) {
            need(argc, i, 3, cmd);
            current = load(argv[i + 1], argv[i + 2], argv[i + 3]);
            in = &instances[current];
            i += 3;
            continue;
        }
        if (strcmp(cmd, "use") == 0) {
            need(argc, i, 1, cmd);
            current = atoi(argv[++i]);
            if (current < 0 || current >= nInstances) {
                fprintf(stderr, "no instance %d\n", current);
                return 2;
            }
            in = &instances[current];
            continue;
        }
        if (!in) {
            fprintf(stderr, "command %s before the first load\n", cmd);
            return 2;
        }
        fmi2Component c = in->component;
        if (strcmp(cmd, "set") == 0) {
            need(argc, i, 2, cmd);
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            double value = strtod(argv[i + 2], NULL);
            i += 2;
            if (check("fmi2SetReal", in->setReal(c, &vr, 1, &value))) return 1;
        } else if (strcmp(cmd, "seti") == 0) {
            need(argc, i, 2, cmd);
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            int value = (int)strtol(argv[i + 2], NULL, 10);
            i += 2;
            if (check("fmi2SetInteger", in->setInteger(c, &vr, 1, &value))) return 1;
        } else if (strcmp(cmd, "sets") == 0) {
            need(argc, i, 2, cmd);
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
            const char *value = argv[i + 2];
            i += 2;
            if (check("fmi2SetString", in->setString(c, &vr, 1, &value))) return 1;
        } else if (strcmp(cmd, "init") == 0) {
            if (check("fmi2SetupExperiment", in->setupExperiment(c, 0, 0.0, 0.0, 0, 0.0))) return 1;
            if (check("fmi2EnterInitializationMode", in->enterInitializationMode(c))) return 1;
            if (check("fmi2ExitInitializationMode", in->exitInitializationMode(c))) return 1;
        } else if (strcmp(cmd, "step") == 0) {
            need(argc, i, 1, cmd);
            double h = strtod(argv[++i], NULL);
            if (check("fmi2DoStep", in->doStep(c, in->time, h, 1))) return 1;
            in->time += h;
        } else if (strcmp(cmd, "get") == 0) {
            printf("get %d t=%.17g", current, in->time);
            while (i + 1 < argc && argv[i + 1][0] >= '0' && argv[i + 1][0] <= '9') {
                fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
                double value;
                fmi2Status st = in->getReal(c, &vr, 1, &value);
                if (st >= fmi2Error) {
                    putchar('\n');
                    check("fmi2GetReal", st);
                    return 1;
                }
                printf(" %u=%.17g", vr, value);
            }
            putchar('\n');
        } else if (strcmp(cmd, "exit") == 0) {
            printf("exit\n");
            fflush(stdout);
            exit(0);
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 2;
        }
    }
    for (int k = nInstances - 1; k >= 0; k--) {
        if (check("fmi2Terminate", instances[k].terminate(instances[k].component))) return 1;
        instances[k].freeInstance(instances[k].component);
    }
    printf("done\n");
    return 0;
}
