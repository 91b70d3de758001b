/* HardStopLink: the single link with a hard stop at theta_stop (restitution e).
 *
 * Free flight: the single-link equations; event indicator z = theta_stop - theta.
 * Contact (in_contact = 1, reached by a bounce slower than omega_rest while pushed into
 * the stop): theta = theta_stop, omega = 0 held; z = net torque, so the link leaves the
 * stop when the net torque stops pushing into it. */
#include <math.h>

#include "model_gen.h"

/* After an event the link is put this far on the free side of the stop [rad], so that the
 * indicator is clearly in the domain it moves into: a slow rebound that leaves and comes
 * back within one solver step is then still a sign change. */
#define FREE_SIDE 1e-12

static double net_torque(const double *v)
{
    return v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_theta]) - v[VR_c] * v[VR_omega] + v[VR_T]
           + v[VR_T_dist];
}

void model_derivatives(const double *v, double *dx)
{
    if (v[VR_in_contact] != 0.0) {
        dx[STATE_theta] = 0.0;
        dx[STATE_omega] = 0.0;
        return;
    }
    dx[STATE_theta] = v[VR_omega];
    dx[STATE_omega] = net_torque(v) / (v[VR_m] * v[VR_l] * v[VR_l]);
}

void model_event_indicators(const double *v, double *z)
{
    z[EVENT_stop_indicator] = v[VR_in_contact] != 0.0 ? net_torque(v)
                                                       : v[VR_theta_stop] - v[VR_theta];
}

/* Called when z changed its domain: an impact (moving into the stop), the link leaving
 * the stop (nothing to do), or the end of a contact. */
void model_event_update(double *v)
{
    double rebound;
    if (v[VR_in_contact] != 0.0) {
        if (net_torque(v) <= 0.0) {
            v[VR_in_contact] = 0.0;
            v[VR_theta] = v[VR_theta_stop] - FREE_SIDE;
        }
        return;
    }
    if (!(v[VR_omega] > 0.0)) return;
    rebound = v[VR_e] * v[VR_omega];
    v[VR_omega] = rebound > v[VR_omega_rest] ? -rebound : 0.0;
    v[VR_theta] = v[VR_theta_stop] - FREE_SIDE;
    if (v[VR_omega] == 0.0 && net_torque(v) > 0.0) {
        v[VR_theta] = v[VR_theta_stop];
        v[VR_in_contact] = 1.0;
    }
}
