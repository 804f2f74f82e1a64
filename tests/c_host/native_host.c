/*
 * A plain FMI 2.0 co-simulation host for the native ipoc_cosim FMUs: it links no Python, sets no environment
 * and loads each FMU binary with dlopen(RTLD_NOW | RTLD_LOCAL), as any C importer does.
 *
 * It runs the closed loop plant <-> controller (Gauss-Seidel: the controller reads the plant's state at t_k,
 * the plant steps with the held u) REPEATS times in one process, each time
 *   fmi2Instantiate (both) -> fmi2SetupExperiment -> fmi2EnterInitializationMode -> set the plant's initial
 *   state x_d0..dphi0 -> fmi2ExitInitializationMode -> STEPS x (get the state, set it on the controller, get u,
 *   set u on the plant, fmi2DoStep both) -> fmi2Terminate -> fmi2FreeInstance (both),
 * and prints "x <repeat> <x_d> <dx_d> <phi> <dphi> <u>" (%.17g) with the final state and the last u.
 *
 * Usage:
 *   native_host PLANT_SO PLANT_GUID CONTROLLER_SO CONTROLLER_GUID REPEATS STEPS H  x_d0 dx_d0 phi0 dphi0
 *               VR_PLANT(u x_d dx_d phi dphi x_d0 dx_d0 phi0 dphi0)  VR_CONTROLLER(x_d dx_d phi dphi u)
 * exit code 0 on success, 1 on an FMI error status, 2 on bad arguments, 3 if a library or symbol is missing.
 */
#define HOST_NAME "native_host"
#include "host_common.h"

static void host_exit(int status) { exit(status); }

typedef struct {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *leave;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Api;

static Api load(const char *path)
{
    Api api;
    api.lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (api.lib == NULL) {
        fprintf(stderr, "native_host: cannot load %s: %s\n", path, dlerror());
        host_exit(3);
    }
    *(void **)(&api.instantiate) = symbol(api.lib, "fmi2Instantiate");
    *(void **)(&api.setup) = symbol(api.lib, "fmi2SetupExperiment");
    *(void **)(&api.enter) = symbol(api.lib, "fmi2EnterInitializationMode");
    *(void **)(&api.leave) = symbol(api.lib, "fmi2ExitInitializationMode");
    *(void **)(&api.set_real) = symbol(api.lib, "fmi2SetReal");
    *(void **)(&api.get_real) = symbol(api.lib, "fmi2GetReal");
    *(void **)(&api.do_step) = symbol(api.lib, "fmi2DoStep");
    *(void **)(&api.terminate) = symbol(api.lib, "fmi2Terminate");
    *(void **)(&api.free_instance) = symbol(api.lib, "fmi2FreeInstance");
    return api;
}

int main(int argc, char **argv)
{
    if (argc != 12 + 9 + 5) {
        fprintf(stderr, "usage: %s PLANT_SO PLANT_GUID CONTROLLER_SO CONTROLLER_GUID REPEATS STEPS H "
                        "x_d0 dx_d0 phi0 dphi0 VR_PLANT*9 VR_CONTROLLER*5\n", argv[0]);
        return 2;
    }
    Api plant = load(argv[1]);
    Api ctrl = load(argv[3]);
    long repeats = strtol(argv[5], NULL, 10), steps = strtol(argv[6], NULL, 10);
    double h = number(argv[7]);
    fmi2Real x0[4];
    for (int i = 0; i < 4; ++i)
        x0[i] = number(argv[8 + i]);
    fmi2ValueReference pv[9], cv[5];
    for (int i = 0; i < 9; ++i)
        pv[i] = (fmi2ValueReference)strtoul(argv[12 + i], NULL, 10);
    for (int i = 0; i < 5; ++i)
        cv[i] = (fmi2ValueReference)strtoul(argv[21 + i], NULL, 10);
    /* pv: u, x_d, dx_d, phi, dphi, x_d0, dx_d0, phi0, dphi0; cv: x_d, dx_d, phi, dphi, u */
    fmi2CallbackFunctions callbacks = {host_logger, calloc, free, NULL, NULL};

    for (long k = 0; k < repeats; ++k) {
        fmi2Component p = plant.instantiate("plant", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
        fmi2Component c = ctrl.instantiate("controller", fmi2CoSimulation, argv[4], "", &callbacks, fmi2False,
                                           fmi2False);
        if (p == NULL || c == NULL) {
            fprintf(stderr, "native_host: fmi2Instantiate failed\n");
            return 1;
        }
        CHECK(plant.setup(p, fmi2False, 0.0, 0.0, fmi2False, 0.0), "plant fmi2SetupExperiment");
        CHECK(ctrl.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "controller fmi2SetupExperiment");
        CHECK(plant.enter(p), "plant fmi2EnterInitializationMode");
        CHECK(ctrl.enter(c), "controller fmi2EnterInitializationMode");
        CHECK(plant.set_real(p, pv + 5, 4, x0), "plant fmi2SetReal x0");
        CHECK(plant.leave(p), "plant fmi2ExitInitializationMode");
        CHECK(ctrl.leave(c), "controller fmi2ExitInitializationMode");
        fmi2Real x[4] = {0.0, 0.0, 0.0, 0.0}, u = 0.0;
        double t = 0.0;
        for (long i = 0; i < steps; ++i) {
            CHECK(plant.get_real(p, pv + 1, 4, x), "plant fmi2GetReal");
            CHECK(ctrl.set_real(c, cv, 4, x), "controller fmi2SetReal");
            CHECK(ctrl.get_real(c, cv + 4, 1, &u), "controller fmi2GetReal");
            CHECK(plant.set_real(p, pv, 1, &u), "plant fmi2SetReal u");
            CHECK(plant.do_step(p, t, h, fmi2True), "plant fmi2DoStep");
            CHECK(ctrl.do_step(c, t, h, fmi2True), "controller fmi2DoStep");
            t = (double)(i + 1) * h;
        }
        CHECK(plant.get_real(p, pv + 1, 4, x), "plant fmi2GetReal");
        printf("x %ld %.17g %.17g %.17g %.17g %.17g\n", k, x[0], x[1], x[2], x[3], u);
        CHECK(plant.terminate(p), "plant fmi2Terminate");
        CHECK(ctrl.terminate(c), "controller fmi2Terminate");
        plant.free_instance(p);
        ctrl.free_instance(c);
    }
    dlclose(ctrl.lib);
    dlclose(plant.lib);
    return 0;
}
