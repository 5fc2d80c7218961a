// Field access for the few mjModel / mjData members anf reads.
// Written in C so that the offsets come from MuJoCo's own headers instead of a
// hand transcription of two structs with hundreds of fields.
#include <mujoco/mujoco.h>

#if mjVERSION_HEADER != 222
#error "anf's MuJoCo binding is written for MuJoCo 2.2.2 headers (libmujoco-dev 2.2.2)"
#endif

typedef struct {
  int nq, nv, nu, nbody;
  double timestep;
  const mjtNum* qpos0;
  const mjtNum* body_mass;
  const mjtNum* actuator_ctrlrange;
} anf_model_view;

typedef struct {
  mjtNum* qpos;
  mjtNum* qvel;
  mjtNum* ctrl;
  mjtNum* xipos;
  mjtNum* cinert;
  mjtNum* cvel;
  mjtNum* qfrc_actuator;
  mjtNum* cfrc_ext;
  mjtNum* time;
  mjtNum* qacc_warmstart;
} anf_data_view;

void anf_model_view_get(const mjModel* m, anf_model_view* out) {
  out->nq = m->nq;
  out->nv = m->nv;
  out->nu = m->nu;
  out->nbody = m->nbody;
  out->timestep = m->opt.timestep;
  out->qpos0 = m->qpos0;
  out->body_mass = m->body_mass;
  out->actuator_ctrlrange = m->actuator_ctrlrange;
}

void anf_data_view_get(mjData* d, anf_data_view* out) {
  out->qpos = d->qpos;
  out->qvel = d->qvel;
  out->ctrl = d->ctrl;
  out->xipos = d->xipos;
  out->cinert = d->cinert;
  out->cvel = d->cvel;
  out->qfrc_actuator = d->qfrc_actuator;
  out->cfrc_ext = d->cfrc_ext;
  out->time = &d->time;
  out->qacc_warmstart = d->qacc_warmstart;
}

int anf_header_version(void) { return mjVERSION_HEADER; }
