/* The FMI 2.0 logger callback is variadic (printf style), which stable Rust cannot define: this
   formats the message and hands it to emslev_fmu_log (Rust, in emslev-fmu's ffi.rs). */
#include <stdarg.h>
#include <stdio.h>

extern void emslev_fmu_log(void *env, int status, const char *category, const char *message);

void emslev_fmi2_logger(void *env, const char *instance, int status, const char *category,
                        const char *message, ...) {
    char buf[4096];
    va_list ap;
    (void)instance;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "", ap);
    va_end(ap);
    emslev_fmu_log(env, status, category, buf);
}
