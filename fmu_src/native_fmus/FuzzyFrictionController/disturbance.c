/* The extended-state observer of the lumped disturbance torque (controller/disturbance.py). */
#include "controller.h"
#include "pynumbers.h"

int ffc_eso_gains(double bandwidth, double h, double J, double gain[3], char *message, size_t size)
{
    double em1;
    if (pynum_expm1(-bandwidth * h, &em1, message, size) != 0)
        return -1;
    double c = -em1; /* 1 - p without cancellation */
    double p = 1.0 - c;
    double l_d;
    if (pynum_divide(J * c * c * c, h * h, &l_d, message, size) != 0)
        return -1;
    gain[0] = 1.0 - p * p * p;
    gain[1] = (3.0 * c * c - 1.5 * c * c * c) / h;
    gain[2] = l_d;
    return 0;
}

void ffc_eso_correct(const double state[3], double q, const double gain[3], double corrected[3])
{
    double innovation = q - state[0];
    corrected[0] = state[0] + gain[0] * innovation;
    corrected[1] = state[1] + gain[1] * innovation;
    corrected[2] = state[2] + gain[2] * innovation;
}

void ffc_eso_predict(const double state[3], double tau, double friction, double h, double J, double next[3])
{
    double acceleration = (tau - friction + state[2]) / J;
    next[0] = state[0] + h * state[1] + 0.5 * h * h * acceleration;
    next[1] = state[1] + h * acceleration;
    next[2] = state[2];
}
