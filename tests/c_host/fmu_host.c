/*
 * A minimal non-Python FMI 2.0 co-simulation host for the ipoc_cosim controller FMUs.
 *
 * It loads libpython with RTLD_GLOBAL first (a pythonfmu FMU binary leaves the Python C-API symbols
 * undefined and embeds an interpreter through them), then the FMU's binaries/linux64/<model>.so, and runs
 *   fmi2Instantiate -> fmi2SetupExperiment -> fmi2EnterInitializationMode -> fmi2ExitInitializationMode
 *   -> (for each state: fmi2SetReal on the four inputs, fmi2GetReal u) -> fmi2Terminate -> fmi2FreeInstance.
 *
 * Usage:
 *   fmu_host LIBPYTHON FMU_SO RESOURCES_URI GUID VR_XD VR_DXD VR_PHI VR_DPHI VR_U  x_d dx_d phi dphi  [...]
 * prints one line "u <x_d> <dx_d> <phi> <dphi> <u>" (%.17g) per state (the FMU logs to stderr); exit code 0 on success, 1 on an
 * FMI error, 2 on bad arguments, 3 if a library or symbol cannot be loaded.
 * The embedded interpreter needs PYTHONHOME (the base installation) and PYTHONPATH (a site-packages
 * directory with numpy) in the environment.
 *
 * Before it exits the host calls the binary's finalizePythonInterpreter() (exported by pythonfmu 0.7): the
 * binary keeps its interpreter state in a static shared_ptr whose C++ destructor runs first at exit, and
 * then the library's __attribute__((destructor)) resets the same, already destroyed pointer -- a
 * use-after-free that can corrupt the heap ("free(): corrupted unsorted chunks"). dlclose() does not help:
 * the binary defines GNU unique symbols, so glibc never unloads it. Reset early, both find it empty.
 */
#define HOST_NAME "fmu_host"
#include "host_common.h"

typedef void release_state_type(void);
static release_state_type *release_state = NULL; /* pythonfmu's finalizePythonInterpreter, if exported */

/* the end of the process once the FMU's binary is loaded: release pythonfmu's state, then exit */
static void host_exit(int status)
{
    if (release_state != NULL)
        release_state();
    exit(status);
}

int main(int argc, char **argv)
{
    if (argc < 14 || (argc - 10) % 4 != 0) {
        fprintf(stderr, "usage: %s LIBPYTHON FMU_SO RESOURCES_URI GUID VR_XD VR_DXD VR_PHI VR_DPHI VR_U "
                        "x_d dx_d phi dphi [...]\n", argv[0]);
        return 2;
    }
    if (dlopen(argv[1], RTLD_NOW | RTLD_GLOBAL) == NULL) {
        fprintf(stderr, "fmu_host: cannot load libpython %s: %s\n", argv[1], dlerror());
        return 3;
    }
    void *fmu = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (fmu == NULL) {
        fprintf(stderr, "fmu_host: cannot load the FMU binary %s: %s\n", argv[2], dlerror());
        return 3;
    }
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)symbol(fmu, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)symbol(fmu, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)symbol(fmu, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)symbol(fmu, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)symbol(fmu, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)symbol(fmu, "fmi2GetReal");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)symbol(fmu, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)symbol(fmu, "fmi2FreeInstance");
    *(void **)(&release_state) = dlsym(fmu, "finalizePythonInterpreter"); /* optional: NULL if absent */

    fmi2ValueReference inputs[4];
    for (int i = 0; i < 4; ++i)
        inputs[i] = (fmi2ValueReference)strtoul(argv[5 + i], NULL, 10);
    fmi2ValueReference output = (fmi2ValueReference)strtoul(argv[9], NULL, 10);

    fmi2CallbackFunctions callbacks = {host_logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_host", fmi2CoSimulation, argv[4], argv[3], &callbacks, fmi2False, fmi2True);
    if (c == NULL) {
        fprintf(stderr, "fmu_host: fmi2Instantiate failed\n");
        host_exit(1);
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(leave(c), "fmi2ExitInitializationMode");
    for (int k = 10; k < argc; k += 4) {
        fmi2Real x[4], u = 0.0;
        for (int i = 0; i < 4; ++i)
            x[i] = number(argv[k + i]);
        CHECK(set_real(c, inputs, 4, x), "fmi2SetReal");
        CHECK(get_real(c, &output, 1, &u), "fmi2GetReal");
        printf("u %.17g %.17g %.17g %.17g %.17g\n", x[0], x[1], x[2], x[3], u);
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    host_exit(0);
}
