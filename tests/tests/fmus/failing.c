/* A deliberately failing FMI 3.0 co-simulation FMU for emslev's tests (not a Reference FMU):
   y = u (a feedthrough), and doStep number `fail_at` (1-based) returns fmi3Error with a log
   message, or, when `crash` is 1, dereferences a null pointer (a segfault inside the FMU).
   Value references: 1 u (input), 2 y (output), 3 fail_at (parameter), 4 crash (parameter). */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

typedef void *fmi3Instance;
typedef int fmi3Status; /* OK 0, Warning 1, Discard 2, Error 3, Fatal 4 */
typedef void (*fmi3LogMessageCallback)(void *env, fmi3Status status, const char *category,
                                       const char *message);

typedef struct {
    double u, fail_at, crash;
    long steps;
    void *env;
    fmi3LogMessageCallback log;
} Model;

fmi3Instance fmi3InstantiateCoSimulation(const char *name, const char *token, const char *res,
                                         bool visible, bool logging, bool event_mode,
                                         bool early_return, const uint32_t *req, size_t nreq,
                                         void *env, fmi3LogMessageCallback log, void *update) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)event_mode;
    (void)early_return; (void)req; (void)nreq; (void)update;
    Model *m = calloc(1, sizeof(Model));
    if (!m) return NULL;
    m->fail_at = -1;
    m->env = env;
    m->log = log;
    return m;
}

void fmi3FreeInstance(fmi3Instance i) { free(i); }
fmi3Status fmi3EnterConfigurationMode(fmi3Instance i) { (void)i; return 0; }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance i) { (void)i; return 0; }
fmi3Status fmi3EnterInitializationMode(fmi3Instance i, bool td, double tol, double t0, bool sd,
                                       double stop) {
    (void)i; (void)td; (void)tol; (void)t0; (void)sd; (void)stop;
    return 0;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance i) { (void)i; return 0; }
fmi3Status fmi3Terminate(fmi3Instance i) { (void)i; return 0; }

fmi3Status fmi3GetFloat64(fmi3Instance i, const uint32_t vr[], size_t n, double v[], size_t nv) {
    Model *m = i;
    for (size_t k = 0; k < n && k < nv; k++) v[k] = vr[k] == 2 ? m->u : 0.0;
    return 0;
}
fmi3Status fmi3SetFloat64(fmi3Instance i, const uint32_t vr[], size_t n, const double v[],
                          size_t nv) {
    Model *m = i;
    for (size_t k = 0; k < n && k < nv; k++) {
        if (vr[k] == 1) m->u = v[k];
        if (vr[k] == 3) m->fail_at = v[k];
        if (vr[k] == 4) m->crash = v[k];
    }
    return 0;
}

#define UNUSED_GET(T, N) \
    fmi3Status N(fmi3Instance i, const uint32_t vr[], size_t n, T v[], size_t nv) { \
        (void)i; (void)vr; (void)n; (void)v; (void)nv; return 3; }
#define UNUSED_SET(T, N) \
    fmi3Status N(fmi3Instance i, const uint32_t vr[], size_t n, const T v[], size_t nv) { \
        (void)i; (void)vr; (void)n; (void)v; (void)nv; return 3; }
UNUSED_GET(float, fmi3GetFloat32)
UNUSED_SET(float, fmi3SetFloat32)
UNUSED_SET(int8_t, fmi3SetInt8)
UNUSED_SET(int16_t, fmi3SetInt16)
UNUSED_SET(int32_t, fmi3SetInt32)
UNUSED_SET(int64_t, fmi3SetInt64)
UNUSED_SET(uint8_t, fmi3SetUInt8)
UNUSED_SET(uint16_t, fmi3SetUInt16)
UNUSED_SET(uint32_t, fmi3SetUInt32)
UNUSED_SET(uint64_t, fmi3SetUInt64)
UNUSED_SET(bool, fmi3SetBoolean)

fmi3Status fmi3DoStep(fmi3Instance i, double t, double h, bool no_set, bool *event,
                      bool *terminate, bool *early, double *last) {
    Model *m = i;
    (void)h; (void)no_set;
    *event = false;
    *terminate = false;
    *early = false;
    *last = t + h;
    m->steps++;
    if (m->fail_at > 0 && m->steps >= (long)m->fail_at) {
        if (m->crash != 0) {
            volatile int *p = NULL;
            return *p;
        }
        if (m->log) m->log(m->env, 3, "logStatusError", "the test FMU fails here on purpose");
        return 3;
    }
    return 0;
}
