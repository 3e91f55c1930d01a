"""C source of the FMI 2.0 status shim put in front of pythonfmu's binary (Linux).

pythonfmu 0.7's C++ wrapper (libpythonfmu-export) has three defects an importer
can feel; the shim, compiled into ``binaries/linux64/<modelIdentifier>.so`` of
each FMU, loads the unchanged pythonfmu library (``pythonfmu-export.so`` next to
it, ``RTLD_LOCAL``) and forwards every ``fmi2*`` call, fixing:

1. **Status**: pythonfmu can only return fmi2OK, fmi2Discard (``do_step`` returned
   False) or fmi2Fatal (a Python exception).  The shim passes its own logger to
   pythonfmu and returns the worst of (pythonfmu's status, the statuses of the
   messages the slave logged during the call, Warning..Error).  A slave reports
   an invalid parameter by logging with ``Fmi2Status.error`` and the FMI
   function returns fmi2Error.
2. **Logging**: pythonfmu drops every message, errors included, unless debug
   logging is on, and passes the message as a printf *format* (a '%' in it is
   undefined behaviour).  The shim keeps pythonfmu's logging on, forwards
   warnings/errors always and other messages only when the importer enabled
   debug logging (``loggingOn`` / ``fmi2SetDebugLogging`` with categories), with
   '%' escaped.
3. **After fmi2Fatal** pythonfmu has already released its Python objects;
   calling it again (fmi2FreeInstance included) releases them twice.  The shim
   answers fmi2Error to every later call and does not forward fmi2FreeInstance.
   Also, ``fmi2GetFMUstate`` with a non-NULL state (meaning: overwrite it)
   leaked the old state; the shim frees it.
4. **Heap corruption at process exit**: pythonfmu keeps its interpreter guard in
   a static ``std::shared_ptr<PyState>`` and resets it from an
   ``__attribute__((destructor))`` function (``finalizePythonInterpreter``).  The
   library has ``STB_GNU_UNIQUE`` symbols, so glibc never unloads it
   (``dlclose`` is a no-op): it is always still loaded at ``exit()``.  There
   glibc runs the C++ static destructors of a ``dlopen``-ed library (registered
   with ``__cxa_atexit`` when it was loaded, i.e. after ``_dl_fini`` was) *before*
   its destructor functions (run by ``_dl_fini``), so
   the shared_ptr's 128-byte control block is freed first and the reset then
   releases it again: it decrements an int inside the freed block -- malloc's
   ``bk`` pointer when the block sits in a bin -- and the process aborts later
   with "corrupted double-linked list" (intermittently: it depends on the heap
   state; valgrind shows the invalid read in finalizePythonInterpreter every
   time).  The shim registers an exit handler right after the ``dlopen`` (exit
   handlers run last-registered first) that calls pythonfmu's
   ``finalizePythonInterpreter`` while the shared_ptr is still alive; its static
   destructor and destructor function then find it empty.  The shim makes
   itself non-unloadable (``RTLD_NODELETE``, like pythonfmu's library) so that
   the handler runs at exit and not when the host unloads the FMU binary (in a
   host that is not Python, that would finalize the interpreter pythonfmu
   started, and numpy cannot be imported again after a re-initialisation).

   That handler is where ``Py_FinalizeEx`` runs in a host that is not Python, so it
   must also run before the exit-time destructors of every library the
   interpreter loaded *after* it was registered: extension modules (numpy,
   scipy, llvmlite) are ``dlopen``-ed during ``fmi2Instantiate`` and later calls,
   and the C++ ones register the destructors of their static objects with
   ``__cxa_atexit`` when they load.  Some of those statics own Python
   references, e.g. scipy's ``_uarray`` module keeps ``BackendNotImplementedError``
   in a static ``py_ref`` and releases it again in its module's ``m_free``.  In a
   Python process ``Py_FinalizeEx`` runs before ``exit()`` (the module frees it,
   the static destructor finds NULL); with the handler registered first, the
   static destructor ran first (decref, pointer kept), then the final GC of
   ``Py_FinalizeEx`` released it a second time: the type object was freed while
   module dicts still held it, and their decrefs wrote into freed memory (in
   every run; it crashed the host at exit when the heap layout made it matter;
   the evidence is in docs/fmu_outside_python.md).
   So the shim registers the handler again whenever the process has loaded a
   library since its last registration (``dl_iterate_phdr``'s ``dlpi_adds``,
   checked after every call forwarded to pythonfmu), and once more in every
   ``fmi2FreeInstance``: the last registration runs first, ``Py_FinalizeEx``
   then precedes those destructors as in a Python process, and the earlier
   registrations find the interpreter already finalised (no-ops).
5. **The Python runtime in a host that is not Python**: ``pythonfmu-export.so`` is
   not linked against libpython; it expects the host process to provide the
   Python C API (a Python host does).  Before loading it, ``fmi2Instantiate``
   looks for ``Py_IsInitialized`` in the process (``dlsym(RTLD_DEFAULT)``).  If
   it is there (fmpy, libcosimpy, any Python process, or an earlier FMU that
   loaded it), nothing is loaded: only the version is checked against the
   build's.  Otherwise the shim loads libpython ``RTLD_GLOBAL``: the path in
   ``ROTORBEARING_LIBPYTHON``, else the build interpreter's, recorded in
   ``resources/python_runtime.txt`` (written by :mod:`._build`).  An
   interpreter embedded without configuration derives its prefix from
   ``python3`` on the host's PATH (another installation's standard library),
   so before pythonfmu's ``Py_Initialize`` the shim sets the Python home
   (``ROTORBEARING_PYTHONHOME``, else the recorded one for the recorded
   library, else the installation prefix above an overriding library that holds
   ``lib/python<version>/os.py``) and the program name (that installation's
   ``bin/python<version>``).  The host's environment is not changed.  Any
   failure (no library, wrong Python version) makes ``fmi2Instantiate`` log
   what to install or set and return NULL.  The build environment's
   site-packages (numpy, scipy) are added by the slave script, see
   :data:`._build.RUNTIME_PREAMBLE`.
6. **Real values without pythonfmu**: per call pythonfmu takes the GIL, builds
   Python lists of the value references and values, calls the slave method by
   name and drains the log queue (``clearLogBuffer``: four attribute strings,
   two method calls), several microseconds per call.  So the slave's
   constructor (:mod:`._shared`, from :class:`._framework.FmuSlave`) registers
   its Real inputs and Real outputs once with ``rotorbearing_shim_attach``
   (found through ``ctypes`` in the FMU binary the host loaded; the shim knows
   which instance is being constructed: ``fmi2Instantiate`` and ``fmi2Reset``
   set a thread-local).  The shim allocates the buffer (``Shared``: the held
   values, ``inputsChanged``, ``outputsCurrent``, the doStep's arguments) and
   then, with no Python at all, serves an ``fmi2SetReal`` whose value
   references are all held inputs (marking the outputs not current) and an
   ``fmi2GetReal`` of held variables when the outputs asked for are current.
   It calls the slave's Python itself (``PyGILState_Ensure`` and
   ``PyObject_CallObject`` of a bound method it borrows, no pythonfmu) only
   where it must: ``fmi2DoStep`` (``_shim_step``) and an ``fmi2GetReal`` of
   outputs that are not current (``_shim_refresh``: the bearings compute on the
   first read after an input change).  Those return bit 0 = failed (fmi2Discard)
   and bit 1 = messages logged; the shim then has pythonfmu deliver them (an
   ``fmi2GetReal`` of no variable drains the log queue through the shim's
   logger), so statuses and messages are those of pythonfmu's path.
   Everything else (parameters, which are not held: validation and rebuild;
   other types; outputs set; FMU state get/set; reset; terminate) goes to
   pythonfmu as before, and every such slave entry point first reads the inputs
   the shim holds and afterwards writes the slave's values back
   (``_framework._synced``): an FMU state holds what the buffer held, a restored
   state is what the buffer then holds.  No shim (another platform) or
   ``ROTORBEARING_SHIM_BUFFER=off``: nothing is attached and every call goes to
   pythonfmu (``tests/test_fmu_shim_buffer.py`` runs the same raw FMI calls both
   ways and compares statuses, values and messages bit for bit).
"""

SHIM_C = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <libgen.h>
#include <ctype.h>
#include <wchar.h>
#include <sys/stat.h>

typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef int fmi2Type;
typedef int fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* The Real buffer shared with the slave (point 6 of the module docstring); the Python side's
   layout is fmus/_shared.py's _Header followed by the values. */
typedef struct {
    double time, step;   /* arguments of the doStep the shim hands to the slave's step method */
    int inputsChanged;   /* set by a served fmi2SetReal; the slave reads the inputs and clears it */
    int outputsCurrent;  /* set by the slave: the outputs held are those of the inputs held */
    double values[];     /* slots [0, nIn): Real inputs, [nIn, n): Real outputs */
} Shared;

typedef struct {
    void* real;
    fmi2CallbackFunctions user;
    fmi2CallbackFunctions inner;
    int userLogging;
    char** categories;
    size_t nCategories;
    int worst;
    int dead;
    Shared* shared;       /* NULL: every call goes to pythonfmu */
    size_t nIn, n;
    int* slotOf;          /* value reference -> slot, -1 if not held */
    size_t nSlotOf;
    void* refresh;        /* borrowed PyObject*: the slave's bound methods, alive as long as the slave */
    void* step;
    char* name;           /* the instance name, for the shim's own messages */
} Shim;

static void* lib = NULL;
static char libError[8192] = "";

#define R(name) static void* r_##name = NULL;
R(fmi2Instantiate) R(fmi2FreeInstance) R(fmi2SetupExperiment) R(fmi2EnterInitializationMode)
R(fmi2ExitInitializationMode) R(fmi2Terminate) R(fmi2Reset) R(fmi2GetReal) R(fmi2GetInteger)
R(fmi2GetBoolean) R(fmi2GetString) R(fmi2SetReal) R(fmi2SetInteger) R(fmi2SetBoolean) R(fmi2SetString)
R(fmi2GetFMUstate) R(fmi2SetFMUstate) R(fmi2FreeFMUstate) R(fmi2SerializedFMUstateSize)
R(fmi2SerializeFMUstate) R(fmi2DeSerializeFMUstate) R(fmi2GetDirectionalDerivative)
R(fmi2SetRealInputDerivatives) R(fmi2GetRealOutputDerivatives) R(fmi2DoStep) R(fmi2CancelStep)
R(fmi2GetStatus) R(fmi2GetRealStatus) R(fmi2GetIntegerStatus) R(fmi2GetBooleanStatus) R(fmi2GetStringStatus)
#undef R

static void (*r_finalizePythonInterpreter)(void) = NULL;

/* Exit handler, see point 4 of the module docstring (idempotent: pythonfmu resets a shared_ptr). */
static void finalizeAtExit(void) {
    if (r_finalizePythonInterpreter) r_finalizePythonInterpreter();
}

static int loadCount(struct dl_phdr_info* info, size_t size, void* data) {
    *(unsigned long long*)data = size >= offsetof(struct dl_phdr_info, dlpi_adds) + sizeof info->dlpi_adds ? info->dlpi_adds : 0;
    return 1;  /* the counter is the same for every object: stop at the first */
}

/* Register the exit handler again if a library was loaded since its last registration (or if
   `always`), so that it runs before that library's exit-time destructors (point 4). */
static void finalizeBeforeLaterLibraries(int always) {
    static unsigned long long registeredAt = 0;
    if (!r_finalizePythonInterpreter) return;
    unsigned long long adds = 0;
    dl_iterate_phdr(loadCount, &adds);
    if ((always || adds != __atomic_load_n(&registeredAt, __ATOMIC_RELAXED)) && atexit(finalizeAtExit) == 0)
        __atomic_store_n(&registeredAt, adds, __ATOMIC_RELAXED);
}

static int loadLibrary(void) {
    if (lib) return 1;
    Dl_info info;
    if (!dladdr((void*)&loadLibrary, &info) || !info.dli_fname) {
        snprintf(libError, sizeof libError, "cannot locate the FMU binary");
        return 0;
    }
    char self[4096];
    snprintf(self, sizeof self, "%s", info.dli_fname);
    char path[4200];
    snprintf(path, sizeof path, "%s/pythonfmu-export.so", dirname(self));
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(libError, sizeof libError, "cannot load %s: %s", path, dlerror());
        return 0;
    }
    /* pythonfmu's library is never unloaded (STB_GNU_UNIQUE symbols); pin this binary too so
       that the exit handler's code stays mapped and it runs at exit only. */
    dlopen(info.dli_fname, RTLD_LAZY | RTLD_NOLOAD | RTLD_NODELETE);
    /* registered after the dlopen: runs before pythonfmu's static destructors */
    r_finalizePythonInterpreter = (void (*)(void)) dlsym(lib, "finalizePythonInterpreter");
    finalizeBeforeLaterLibraries(1);
#define L(name) r_##name = dlsym(lib, #name); if (!r_##name) { snprintf(libError, sizeof libError, "missing " #name); lib = NULL; return 0; }
    L(fmi2Instantiate) L(fmi2FreeInstance) L(fmi2SetupExperiment) L(fmi2EnterInitializationMode)
    L(fmi2ExitInitializationMode) L(fmi2Terminate) L(fmi2Reset) L(fmi2GetReal) L(fmi2GetInteger)
    L(fmi2GetBoolean) L(fmi2GetString) L(fmi2SetReal) L(fmi2SetInteger) L(fmi2SetBoolean) L(fmi2SetString)
    L(fmi2GetFMUstate) L(fmi2SetFMUstate) L(fmi2FreeFMUstate) L(fmi2SerializedFMUstateSize)
    L(fmi2SerializeFMUstate) L(fmi2DeSerializeFMUstate) L(fmi2GetDirectionalDerivative)
    L(fmi2SetRealInputDerivatives) L(fmi2GetRealOutputDerivatives) L(fmi2DoStep) L(fmi2CancelStep)
    L(fmi2GetStatus) L(fmi2GetRealStatus) L(fmi2GetIntegerStatus) L(fmi2GetBooleanStatus) L(fmi2GetStringStatus)
#undef L
    return 1;
}

/* ---- Python runtime, point 5 of the module docstring ---------------------------------- */
typedef struct {
    char version[64];      /* major.minor of the build interpreter, e.g. 3.11 */
    char fullVersion[64];  /* e.g. 3.11.7 */
    char libpython[4096];
    char home[4096];
    char executable[4096];
} Runtime;

static int pythonReady = 0;
static char runtimeFile[4400] = "";

static int isFile(const char* path) { struct stat st; return stat(path, &st) == 0 && S_ISREG(st.st_mode); }

/* resources folder from fmi2Instantiate's file URI (percent-decoded); next to binaries/ otherwise */
static void resourcesDir(fmi2String uri, char* out, size_t n) {
    const char* p = NULL;
    if (uri && strncmp(uri, "file://", 7) == 0) {
        p = uri + 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (uri && strncmp(uri, "file:/", 6) == 0) {
        p = uri + 5;
    }
    if (p && *p == '/') {
        size_t k = 0;
        for (; *p && k + 1 < n; p++) {
            if (p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
                char hex[3] = {p[1], p[2], 0};
                out[k++] = (char)strtol(hex, NULL, 16);
                p += 2;
            } else {
                out[k++] = *p;
            }
        }
        out[k] = 0;
        while (k > 1 && out[k - 1] == '/') out[--k] = 0;
        return;
    }
    Dl_info info;
    char self[4096] = "";
    if (dladdr((void*)&resourcesDir, &info) && info.dli_fname) snprintf(self, sizeof self, "%s", info.dli_fname);
    /* <fmu>/binaries/linux64/<id>.so -> <fmu>/resources */
    char* d = dirname(dirname(dirname(self)));
    snprintf(out, n, "%s/resources", d);
}

static void copyValue(char* dst, size_t n, const char* value) {
    snprintf(dst, n, "%s", value);
    size_t k = strlen(dst);
    while (k > 0 && (dst[k - 1] == '\n' || dst[k - 1] == '\r')) dst[--k] = 0;
}

/* resources/python_runtime.txt: "key=value" lines, '#' comments */
static int readRuntime(const char* resources, Runtime* rt) {
    memset(rt, 0, sizeof *rt);
    snprintf(runtimeFile, sizeof runtimeFile, "%s/python_runtime.txt", resources);
    FILE* f = fopen(runtimeFile, "r");
    if (!f) return 0;
    char line[8192];
    while (fgets(line, sizeof line, f)) {
        char* eq = strchr(line, '=');
        if (line[0] == '#' || !eq) continue;
        *eq = 0;
        const char* v = eq + 1;
        if (strcmp(line, "version") == 0) copyValue(rt->version, sizeof rt->version, v);
        else if (strcmp(line, "full_version") == 0) copyValue(rt->fullVersion, sizeof rt->fullVersion, v);
        else if (strcmp(line, "libpython") == 0) copyValue(rt->libpython, sizeof rt->libpython, v);
        else if (strcmp(line, "home") == 0) copyValue(rt->home, sizeof rt->home, v);
        else if (strcmp(line, "executable") == 0) copyValue(rt->executable, sizeof rt->executable, v);
    }
    fclose(f);
    return 1;
}

/* 1 if Py_GetVersion() ("3.11.7 (main, ...)") is of the same major.minor as `want` ("3.11") */
static int sameVersion(const char* actual, const char* want) {
    size_t n = strlen(want);
    return n > 0 && strncmp(actual, want, n) == 0 && (actual[n] == '.' || actual[n] == ' ' || actual[n] == 0);
}

/* "3.11.7" of Py_GetVersion()'s "3.11.7 (main, ...)" */
static const char* versionOf(void* handle) {
    static char number[32];
    const char* (*getVersion)(void) = (const char* (*)(void)) dlsym(handle, "Py_GetVersion");
    const char* full = getVersion ? getVersion() : "unknown";
    size_t n = strcspn(full, " ");
    snprintf(number, sizeof number, "%.*s", (int)(n < sizeof number ? n : sizeof number - 1), full);
    return number;
}

#define NEEDS "This FMU runs its model in CPython %s (Linux x86_64) with numpy and scipy. " \
    "Install that Python as a shared library (built with --enable-shared; Debian/Ubuntu: apt-get install " \
    "libpython%s) with numpy and scipy, then set ROTORBEARING_LIBPYTHON to its libpython%s.so.1.0 and " \
    "ROTORBEARING_PYTHONPATH to the site-packages folder(s) holding numpy and scipy (':'-separated)."

/* Set the Python home and program name before pythonfmu's Py_Initialize (as wide strings). */
static void configureInterpreter(void* py, const char* home, const char* executable) {
    wchar_t* (*decode)(const char*, size_t*) = (wchar_t* (*)(const char*, size_t*)) dlsym(py, "Py_DecodeLocale");
    void (*setHome)(const wchar_t*) = (void (*)(const wchar_t*)) dlsym(py, "Py_SetPythonHome");
    void (*setName)(const wchar_t*) = (void (*)(const wchar_t*)) dlsym(py, "Py_SetProgramName");
    if (!decode) return;
    /* kept for the life of the process: Python may keep the pointers */
    if (home && *home && setHome) { wchar_t* w = decode(home, NULL); if (w) setHome(w); }
    if (executable && *executable && setName && isFile(executable)) { wchar_t* w = decode(executable, NULL); if (w) setName(w); }
}

/* The installation prefix above an overriding libpython: the first ancestor holding lib/python<v>/os.py. */
static int prefixOf(const char* libpython, const char* version, char* out, size_t n) {
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", libpython);
    for (int up = 0; up < 4; up++) {
        char* d = dirname(dir);
        memmove(dir, d, strlen(d) + 1);
        char probe[4400];
        snprintf(probe, sizeof probe, "%s/lib/python%s/os.py", dir, version);
        if (isFile(probe)) { snprintf(out, n, "%s", dir); return 1; }
        if (strcmp(dir, "/") == 0) break;
    }
    return 0;
}

static int ensurePython(fmi2String resourceUri) {
    if (pythonReady) return 1;
    char resources[4096];
    resourcesDir(resourceUri, resources, sizeof resources);
    Runtime rt;
    int haveRuntime = readRuntime(resources, &rt);
    const char* version = haveRuntime && rt.version[0] ? rt.version : "";
    const char* shown = version[0] ? version : "3.x";
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {  /* a Python host, or loaded by an earlier FMU */
        const char* actual = versionOf(RTLD_DEFAULT);
        if (version[0] && !sameVersion(actual, version)) {
            snprintf(libError, sizeof libError, "this process already runs Python %s, but this FMU was built with "
                     "CPython %s (its compiled modules need the same minor version); run it in a CPython %s process "
                     "or rebuild it there", actual, version, version);
            return 0;
        }
        pythonReady = 1;
        return 1;
    }
    const char* override = getenv("ROTORBEARING_LIBPYTHON");
    if (override && !*override) override = NULL;
    if (!override && !(haveRuntime && rt.libpython[0])) {
        snprintf(libError, sizeof libError, "no Python runtime in this process and %s cannot be read (rebuild the FMU "
                 "with rotorbearing, or set ROTORBEARING_LIBPYTHON). " NEEDS, runtimeFile, shown, shown, shown);
        return 0;
    }
    const char* path = override ? override : rt.libpython;
    void* py = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!py) {
        char origin[4600];
        if (override) snprintf(origin, sizeof origin, "given by ROTORBEARING_LIBPYTHON; unset it to use the one recorded in %s", runtimeFile);
        else snprintf(origin, sizeof origin, "the build interpreter's, recorded in %s; ROTORBEARING_LIBPYTHON overrides it", runtimeFile);
        snprintf(libError, sizeof libError, "cannot load the Python runtime %s (%s): %s. " NEEDS, path, origin,
                 dlerror(), shown, shown, shown);
        return 0;
    }
    const char* actual = versionOf(py);
    if (version[0] && !sameVersion(actual, version)) {
        snprintf(libError, sizeof libError, "%s is Python %s, but this FMU was built with CPython %s (its compiled "
                 "modules need the same minor version). " NEEDS, path, actual, version, version, version, version);
        dlclose(py);  /* not left in the process for other FMUs */
        return 0;
    }
    int (*isInitialized)(void) = (int (*)(void)) dlsym(py, "Py_IsInitialized");
    if (!isInitialized) {
        snprintf(libError, sizeof libError, "%s has no Py_IsInitialized: not a Python runtime. " NEEDS,
                 path, shown, shown, shown);
        dlclose(py);
        return 0;
    }
    if (!isInitialized()) {
        const char* home = getenv("ROTORBEARING_PYTHONHOME");
        char derived[4096] = "", exe[4400] = "";
        if (home && *home) {
            snprintf(exe, sizeof exe, "%s/bin/python%s", home, version);
        } else if (!override) {
            home = rt.home;
            snprintf(exe, sizeof exe, "%s", rt.executable);
        } else if (version[0] && prefixOf(path, version, derived, sizeof derived)) {
            home = derived;
            snprintf(exe, sizeof exe, "%s/bin/python%s", derived, version);
        } else {
            home = NULL;  /* Python finds its own prefix; ROTORBEARING_PYTHONHOME sets it */
        }
        configureInterpreter(py, home, exe);
    }
    pythonReady = 1;
    return 1;
}

static int categoryEnabled(Shim* s, fmi2String category) {
    if (!s->userLogging) return 0;
    if (s->nCategories == 0) return 1;
    if (!category) return 0;
    for (size_t i = 0; i < s->nCategories; i++)
        if (strcmp(s->categories[i], category) == 0 || strcmp(s->categories[i], "logAll") == 0) return 1;
    return 0;
}

static void forward(Shim* s, fmi2String instanceName, fmi2Status status, fmi2String category, fmi2String message) {
    if (!s->user.logger) return;
    if (!(status >= fmi2Warning || categoryEnabled(s, category))) return;
    size_t n = strlen(message);
    char* escaped = (char*)malloc(2 * n + 1);
    if (!escaped) return;
    char* p = escaped;
    for (size_t i = 0; i < n; i++) { *p++ = message[i]; if (message[i] == '%') *p++ = '%'; }
    *p = 0;
    s->user.logger(s->user.componentEnvironment, instanceName, status, category, escaped);
    free(escaped);
}

/* pythonfmu calls this with the message as the only format argument (no varargs). */
static void shimLogger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                       fmi2String category, fmi2String message, ...) {
    Shim* s = (Shim*)env;
    if (status > s->worst && status <= fmi2Error) s->worst = status;
    forward(s, instanceName, status, category, message ? message : "");
}

/* every call forwarded to pythonfmu returns through here: Python may have imported a module */
static fmi2Status merge(Shim* s, fmi2Status st) {
    finalizeBeforeLaterLibraries(0);
    if (st == fmi2Fatal) { s->dead = 1; return st; }
    if (s->worst > (int)st) return (fmi2Status)s->worst;
    return st;
}

/* ---- the Real buffer, point 6 of the module docstring ---------------------------------- */
static struct {
    int ready;
    int (*ensure)(void);
    void (*release)(int);
    void* (*call)(void*, void*);
    long (*asLong)(void*);
    void (*decref)(void*);
    void* (*occurred)(void);
    void (*clear)(void);
} py;

static int resolvePython(void) {
    if (py.ready) return 1;
    py.ensure = (int (*)(void)) dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    py.release = (void (*)(int)) dlsym(RTLD_DEFAULT, "PyGILState_Release");
    py.call = (void* (*)(void*, void*)) dlsym(RTLD_DEFAULT, "PyObject_CallObject");
    py.asLong = (long (*)(void*)) dlsym(RTLD_DEFAULT, "PyLong_AsLong");
    py.decref = (void (*)(void*)) dlsym(RTLD_DEFAULT, "Py_DecRef");
    py.occurred = (void* (*)(void)) dlsym(RTLD_DEFAULT, "PyErr_Occurred");
    py.clear = (void (*)(void)) dlsym(RTLD_DEFAULT, "PyErr_Clear");
    py.ready = py.ensure && py.release && py.call && py.asLong && py.decref && py.occurred && py.clear;
    return py.ready;
}

/* the instance whose slave is being constructed in this thread (fmi2Instantiate, fmi2Reset) */
static __thread Shim* attaching = NULL;

static void detach(Shim* s) {
    free(s->shared);
    free(s->slotOf);
    s->shared = NULL;
    s->slotOf = NULL;
    s->nSlotOf = s->n = s->nIn = 0;
    s->refresh = s->step = NULL;
}

/* Called by the slave's constructor (fmus/_shared.py, through ctypes): hold its nIn Real inputs and
   nOut Real outputs, value references vrs[0..nIn+nOut); `refresh` and `step` are the slave's bound
   methods. Returns the buffer, or NULL (no instance being constructed, no Python C API, no memory):
   then every call goes to pythonfmu as before. */
EXPORT Shared* rotorbearing_shim_attach(size_t nIn, size_t nOut, const fmi2ValueReference* vrs,
                                        void* refresh, void* step) {
    Shim* s = attaching;
    if (!s || !refresh || !step || !resolvePython()) return NULL;
    detach(s);
    size_t n = nIn + nOut, maxVr = 0;
    for (size_t i = 0; i < n; i++) if (vrs[i] > maxVr) maxVr = vrs[i];
    Shared* shared = (Shared*)calloc(1, sizeof(Shared) + (n ? n : 1) * sizeof(double));
    int* slotOf = (int*)malloc((maxVr + 1) * sizeof(int));
    if (!shared || !slotOf) { free(shared); free(slotOf); return NULL; }
    for (size_t k = 0; k <= maxVr; k++) slotOf[k] = -1;
    for (size_t i = 0; i < n; i++) slotOf[vrs[i]] = (int)i;
    s->shared = shared; s->slotOf = slotOf; s->nSlotOf = maxVr + 1;
    s->nIn = nIn; s->n = n;
    s->refresh = refresh; s->step = step;
    char message[160];
    snprintf(message, sizeof message, "fmi2SetReal/fmi2GetReal of %zu Real inputs and %zu Real outputs served by "
             "the shim's buffer", nIn, nOut);
    forward(s, s->name ? s->name : "", fmi2OK, "logAll", message);
    return shared;
}

static inline int slotFor(const Shim* s, fmi2ValueReference vr) {
    return vr < s->nSlotOf ? s->slotOf[vr] : -1;
}

/* Call a slave method that takes no argument and returns an int code: bit 0 = failed (fmi2Discard),
   bit 1 = it logged (the shim then has pythonfmu deliver the messages: a getReal of no variable
   drains the slave's log queue). 0 if it raised (the caller then forwards the call to pythonfmu). */
static int callSlave(Shim* s, void* method, fmi2Status* status) {
    int gil = py.ensure();
    void* result = py.call(method, NULL);
    long code = result ? py.asLong(result) : -1;
    if (result) py.decref(result);
    if (py.occurred()) { py.clear(); code = -1; }
    py.release(gil);
    finalizeBeforeLaterLibraries(0);  /* Python may have imported a module */
    if (code < 0) return 0;
    *status = (code & 1) ? fmi2Discard : fmi2OK;
    if (code & 2) {
        fmi2ValueReference none = 0;
        fmi2Real ignored = 0;
        fmi2Status st = ((fmi2Status (*)(void*, const fmi2ValueReference*, size_t, fmi2Real*)) r_fmi2GetReal)(
            s->real, &none, 0, &ignored);
        if (st > *status) *status = st;
        if (st == fmi2Fatal) s->dead = 1;
    }
    if (s->worst > (int)*status) *status = (fmi2Status)s->worst;
    return 1;
}

#define S ((Shim*)c)
#define GUARD if (!c) return fmi2Error; if (S->dead) { forward(S, "", fmi2Error, "logStatusError", "FMU instance unusable after an earlier fmi2Fatal"); return fmi2Error; } S->worst = fmi2OK;
#define FWD(name, sig, ...) return merge(S, ((fmi2Status (*) sig) r_##name)(S->real, __VA_ARGS__))
#define FWD0(name) return merge(S, ((fmi2Status (*)(void*)) r_##name)(S->real))

EXPORT const char* fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char* fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
        fmi2String resources, const fmi2CallbackFunctions* functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!ensurePython(resources) || !loadLibrary()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal, "logStatusFatal", "%s", libError);
        return NULL;
    }
    Shim* s = (Shim*)calloc(1, sizeof(Shim));
    if (!s) return NULL;
    if (functions) s->user = *functions;
    s->inner = s->user;
    s->inner.logger = shimLogger;
    s->inner.componentEnvironment = s;
    s->userLogging = loggingOn ? 1 : 0;
    s->name = strdup(instanceName ? instanceName : "");
    typedef void* (*inst_t)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions*, fmi2Boolean, fmi2Boolean);
    attaching = s;
    s->real = ((inst_t)r_fmi2Instantiate)(instanceName, fmuType, guid, resources, &s->inner, visible, 1);
    attaching = NULL;
    finalizeBeforeLaterLibraries(0);  /* the model's imports (numpy, scipy) happen here */
    if (!s->real) { detach(s); free(s->name); free(s); return NULL; }
    return s;
}

static void freeCategories(Shim* s) {
    for (size_t i = 0; i < s->nCategories; i++) free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->nCategories = 0;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    if (!S->dead) ((void (*)(void*)) r_fmi2FreeInstance)(S->real);
    /* also after statics that registered their destructors without loading a library */
    finalizeBeforeLaterLibraries(1);
    detach(S);
    freeCategories(S);
    free(S->name);
    free(S);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    if (!c) return fmi2Error;
    freeCategories(S);
    S->userLogging = loggingOn ? 1 : 0;
    if (n > 0 && categories) {
        S->categories = (char**)calloc(n, sizeof(char*));
        if (!S->categories) return fmi2Error;
        for (size_t i = 0; i < n; i++) S->categories[i] = strdup(categories[i] ? categories[i] : "");
        S->nCategories = n;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef, fmi2Real stop) {
    GUARD FWD(fmi2SetupExperiment, (void*, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real), tolDef, tol, start, stopDef, stop);
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { GUARD FWD0(fmi2EnterInitializationMode); }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { GUARD FWD0(fmi2ExitInitializationMode); }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { GUARD FWD0(fmi2Terminate); }
EXPORT fmi2Status fmi2Reset(fmi2Component c) {  /* pythonfmu constructs a new slave: it attaches again */
    GUARD
    detach(S);
    attaching = S;
    fmi2Status st = ((fmi2Status (*)(void*)) r_fmi2Reset)(S->real);
    attaching = NULL;
    return merge(S, st);
}

#define GETSET(name, T) \
EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) { \
    GUARD FWD(name, (void*, const fmi2ValueReference*, size_t, T*), vr, nvr, value); }
GETSET(fmi2GetInteger, fmi2Integer)
GETSET(fmi2GetBoolean, fmi2Boolean)
GETSET(fmi2GetString, fmi2String)
GETSET(fmi2SetInteger, const fmi2Integer)
GETSET(fmi2SetBoolean, const fmi2Boolean)
GETSET(fmi2SetString, const fmi2String)

/* Real inputs held in the buffer are set here; anything else (parameters, outputs, unknown value
   references) goes to the slave, which reads the held inputs first. */
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    GUARD
    Shim* s = S;
    if (s->shared) {
        size_t i = 0;
        for (; i < nvr; i++) {
            int slot = slotFor(s, vr[i]);
            if (slot < 0 || (size_t)slot >= s->nIn) break;
        }
        if (i == nvr) {
            for (i = 0; i < nvr; i++) s->shared->values[s->slotOf[vr[i]]] = value[i];
            if (nvr) { s->shared->inputsChanged = 1; s->shared->outputsCurrent = 0; }
            return fmi2OK;
        }
    }
    FWD(fmi2SetReal, (void*, const fmi2ValueReference*, size_t, const fmi2Real*), vr, nvr, value);
}

/* Held inputs and current outputs are read here; outputs that are not current are computed first
   by the slave's refresh method (as pythonfmu's path would, with its warning on a failure). */
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    GUARD
    Shim* s = S;
    if (s->shared) {
        size_t i = 0;
        int outputs = 0;
        for (; i < nvr; i++) {
            int slot = slotFor(s, vr[i]);
            if (slot < 0) break;
            if ((size_t)slot >= s->nIn) outputs = 1;
        }
        fmi2Status st = fmi2OK;
        if (i == nvr && (!outputs || s->shared->outputsCurrent || callSlave(s, s->refresh, &st))
                && (!outputs || s->shared->outputsCurrent) && !s->dead) {
            for (i = 0; i < nvr; i++) value[i] = s->shared->values[s->slotOf[vr[i]]];
            return st;
        }
        if (s->dead) return fmi2Fatal;
        S->worst = fmi2OK;
    }
    FWD(fmi2GetReal, (void*, const fmi2ValueReference*, size_t, fmi2Real*), vr, nvr, value);
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state) {
    GUARD
    fmi2FMUstate old = state ? *state : NULL;
    fmi2Status st = ((fmi2Status (*)(void*, fmi2FMUstate*)) r_fmi2GetFMUstate)(S->real, state);
    if (st <= fmi2Warning && old && old != *state)
        ((fmi2Status (*)(void*, fmi2FMUstate*)) r_fmi2FreeFMUstate)(S->real, &old);
    return merge(S, st);
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    GUARD FWD(fmi2SetFMUstate, (void*, fmi2FMUstate), state);
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* state) {
    GUARD
    if (!state || !*state) return fmi2OK;
    fmi2Status st = ((fmi2Status (*)(void*, fmi2FMUstate*)) r_fmi2FreeFMUstate)(S->real, state);
    *state = NULL;
    return merge(S, st);
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) {
    GUARD FWD(fmi2SerializedFMUstateSize, (void*, fmi2FMUstate, size_t*), state, size);
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    GUARD FWD(fmi2SerializeFMUstate, (void*, fmi2FMUstate, fmi2Byte*, size_t), state, bytes, size);
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state) {
    GUARD FWD(fmi2DeSerializeFMUstate, (void*, const fmi2Byte*, size_t, fmi2FMUstate*), bytes, size, state);
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    GUARD FWD(fmi2GetDirectionalDerivative, (void*, const fmi2ValueReference*, size_t, const fmi2ValueReference*, size_t, const fmi2Real*, fmi2Real*), u, nu, z, nz, dv, dz);
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
        const fmi2Integer order[], const fmi2Real value[]) {
    GUARD FWD(fmi2SetRealInputDerivatives, (void*, const fmi2ValueReference*, size_t, const fmi2Integer*, const fmi2Real*), vr, nvr, order, value);
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
        const fmi2Integer order[], fmi2Real value[]) {
    GUARD FWD(fmi2GetRealOutputDerivatives, (void*, const fmi2ValueReference*, size_t, const fmi2Integer*, fmi2Real*), vr, nvr, order, value);
}
/* the slave's step method does what pythonfmu's doStep would (do_step), without pythonfmu */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    GUARD
    Shim* s = S;
    if (s->shared) {
        fmi2Status st = fmi2OK;
        s->shared->time = t;
        s->shared->step = h;
        if (callSlave(s, s->step, &st)) return s->dead ? fmi2Fatal : st;
        S->worst = fmi2OK;
    }
    FWD(fmi2DoStep, (void*, fmi2Real, fmi2Real, fmi2Boolean), t, h, noSetPrior);
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { GUARD FWD0(fmi2CancelStep); }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
    GUARD FWD(fmi2GetStatus, (void*, fmi2StatusKind, fmi2Status*), s, value);
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
    GUARD FWD(fmi2GetRealStatus, (void*, fmi2StatusKind, fmi2Real*), s, value);
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
    GUARD FWD(fmi2GetIntegerStatus, (void*, fmi2StatusKind, fmi2Integer*), s, value);
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
    GUARD FWD(fmi2GetBooleanStatus, (void*, fmi2StatusKind, fmi2Boolean*), s, value);
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
    GUARD FWD(fmi2GetStringStatus, (void*, fmi2StatusKind, fmi2String*), s, value);
}
"""
