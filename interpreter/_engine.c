/* The propagation engine of one trial's tick, in C (optional: molc.interpreter.tickcode falls
 * back to the generated Python code of the same semantics when this module is not built).
 *
 * Each tick: write the sensor readings into working memory's lists, fire the starters, then
 * breadth first every actor atom triggered by a write (bounded by the activation budget), then
 * step every game atom. Firing an atom: gather its inputs into a dict (NaN for an unwritten
 * slot), test its condition ({t, **registers, **inputs}), call its step, check every output is
 * finite, write the outputs with their provenance, note motor commands, trigger the readers.
 * Engine.run is the whole trial loop (sensors, propagation under memory's lock, subscribers,
 * motors, physics, optional bookkeeping). The rules are those of molc.interpreter.runtime's
 * module doc; tickcode.trial_source is the same loop as generated Python, and the tests
 * compare both, trace byte for byte.
 *
 * Everything the engine touches is a Python object it was given (memory's lists, the Runner's
 * callbacks), so faults, subscriptions and provenance go through the same Python code as in
 * the fallback. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

typedef struct {
    PyObject *port;       /* str */
    PyObject *key;        /* str: the memory key (trace) */
    Py_ssize_t slot;
    PyObject *motor_key;  /* str or NULL */
    Py_ssize_t *readers;
    Py_ssize_t n_readers;
} Output;

typedef struct {
    PyObject *atom, *id, *step, *cond, *regs, *writer, *learn; /* cond, regs may be NULL */
    PyObject **names;
    Py_ssize_t *slots;
    Py_ssize_t n_inputs;  /* -1: competing inputs, gathered by the Python helper */
    Output *outputs;
    Py_ssize_t n_outputs;
    long writer_id;
    int actor, ends;
} Atom;

typedef struct {
    PyObject_HEAD
    Atom *atoms;
    Py_ssize_t n;
    PyObject *values, *last_writer, *last_tick, *seen, *subs, *disabled;
    PyObject *notify, *motors, *motor_writers, *writes;  /* writes: list or NULL (no trace) */
    PyObject *saw, *raised, *non_finite, *holds, *finite, *inputs, *jsonable;
    PyObject *nan, *t_name, *body_writer;
    Py_ssize_t *sensor_slots, n_sensors, *starters, n_starters, *games, n_games;
    long max_activations, activations, body_writer_id;
    long *fired_at, *queued_at, *pending_at;
    Py_ssize_t *queue, queue_cap, queue_len;
    Py_ssize_t *pending, n_pending, *next_pending, n_next;
} Engine;

/* ------------------------------------------------------------------ building */

static Py_ssize_t *int_array(PyObject *seq, Py_ssize_t *n) {
    PyObject *fast = PySequence_Fast(seq, "expected a sequence of ints");
    if (!fast) return NULL;
    *n = PySequence_Fast_GET_SIZE(fast);
    Py_ssize_t *out = PyMem_Calloc(*n ? *n : 1, sizeof(Py_ssize_t));
    if (!out) { Py_DECREF(fast); PyErr_NoMemory(); return NULL; }
    for (Py_ssize_t k = 0; k < *n; k++) {
        out[k] = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(fast, k));
        if (out[k] == -1 && PyErr_Occurred()) { PyMem_Free(out); Py_DECREF(fast); return NULL; }
    }
    Py_DECREF(fast);
    return out;
}

static PyObject *item(PyObject *d, const char *key) {
    PyObject *v = PyDict_GetItemString(d, key);  /* borrowed */
    if (!v) PyErr_Format(PyExc_KeyError, "engine spec lacks %s", key);
    return v;
}

static PyObject *keep(PyObject *v) { Py_XINCREF(v); return v; }
static PyObject *keep_or_null(PyObject *v) { return v == Py_None ? NULL : keep(v); }

static int build_atom(Atom *a, PyObject *spec) {
    PyObject *v;
#define FETCH(key) if (!(v = item(spec, key))) return -1
    FETCH("atom");
    a->atom = keep(v);
    FETCH("id");
    a->id = keep(v);
    FETCH("step");
    a->step = keep(v);
    FETCH("cond");
    a->cond = keep_or_null(v);
    FETCH("regs");
    a->regs = keep_or_null(v);
    FETCH("writer");
    a->writer = keep(v);
    a->writer_id = PyLong_AsLong(v);
    FETCH("actor");
    a->actor = PyObject_IsTrue(v);
    a->learn = keep(a->actor ? Py_True : Py_False);
    FETCH("ends");
    a->ends = PyObject_IsTrue(v);
#undef FETCH
    if (!(v = item(spec, "inputs"))) return -1;
    if (v == Py_None) {
        a->n_inputs = -1;
    } else {
        Py_ssize_t n = PyList_Size(v);
        if (n < 0) return -1;
        a->n_inputs = n;
        a->names = PyMem_Calloc(n ? n : 1, sizeof(PyObject *));
        a->slots = PyMem_Calloc(n ? n : 1, sizeof(Py_ssize_t));
        if (!a->names || !a->slots) { PyErr_NoMemory(); return -1; }
        for (Py_ssize_t k = 0; k < n; k++) {
            PyObject *pair = PyList_GET_ITEM(v, k);
            a->names[k] = keep(PyTuple_GetItem(pair, 0));
            a->slots[k] = PyLong_AsSsize_t(PyTuple_GetItem(pair, 1));
            if (PyErr_Occurred()) return -1;
        }
    }
    if (!(v = item(spec, "outputs"))) return -1;
    Py_ssize_t m = PyList_Size(v);
    if (m < 0) return -1;
    a->n_outputs = m;
    a->outputs = PyMem_Calloc(m ? m : 1, sizeof(Output));
    if (!a->outputs) { PyErr_NoMemory(); return -1; }
    for (Py_ssize_t k = 0; k < m; k++) {
        PyObject *o = PyList_GET_ITEM(v, k);  /* (port, key, slot, motor key or None, readers) */
        Output *out = &a->outputs[k];
        if (!PyTuple_Check(o) || PyTuple_GET_SIZE(o) != 5) {
            PyErr_SetString(PyExc_TypeError, "an output is (port, key, slot, motor, readers)");
            return -1;
        }
        out->port = keep(PyTuple_GET_ITEM(o, 0));
        out->key = keep(PyTuple_GET_ITEM(o, 1));
        out->slot = PyLong_AsSsize_t(PyTuple_GET_ITEM(o, 2));
        out->motor_key = keep_or_null(PyTuple_GET_ITEM(o, 3));
        out->readers = int_array(PyTuple_GET_ITEM(o, 4), &out->n_readers);
        if (!out->readers || PyErr_Occurred()) return -1;
    }
    return 0;
}

static void Engine_dealloc(Engine *e) {
    for (Py_ssize_t i = 0; e->atoms && i < e->n; i++) {
        Atom *a = &e->atoms[i];
        Py_XDECREF(a->atom); Py_XDECREF(a->id); Py_XDECREF(a->step); Py_XDECREF(a->cond);
        Py_XDECREF(a->regs); Py_XDECREF(a->writer); Py_XDECREF(a->learn);
        for (Py_ssize_t k = 0; a->names && k < a->n_inputs; k++) Py_XDECREF(a->names[k]);
        PyMem_Free(a->names); PyMem_Free(a->slots);
        for (Py_ssize_t k = 0; a->outputs && k < a->n_outputs; k++) {
            Output *o = &a->outputs[k];
            Py_XDECREF(o->port); Py_XDECREF(o->key); Py_XDECREF(o->motor_key);
            PyMem_Free(o->readers);
        }
        PyMem_Free(a->outputs);
    }
    PyMem_Free(e->atoms);
    PyObject **objs[] = {&e->values, &e->last_writer, &e->last_tick, &e->seen, &e->subs,
                         &e->disabled, &e->notify, &e->motors, &e->motor_writers, &e->writes,
                         &e->saw, &e->raised, &e->non_finite, &e->holds, &e->finite,
                         &e->inputs, &e->jsonable, &e->nan, &e->t_name, &e->body_writer};
    for (size_t k = 0; k < sizeof(objs) / sizeof(objs[0]); k++) Py_CLEAR(*objs[k]);
    PyMem_Free(e->sensor_slots); PyMem_Free(e->starters); PyMem_Free(e->games);
    PyMem_Free(e->fired_at); PyMem_Free(e->queued_at); PyMem_Free(e->pending_at);
    PyMem_Free(e->queue); PyMem_Free(e->pending); PyMem_Free(e->next_pending);
    Py_TYPE(e)->tp_free((PyObject *)e);
}

static int Engine_init(Engine *e, PyObject *args, PyObject *kw) {
    PyObject *spec, *v;
    if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &spec)) return -1;
    static const char *names[] = {"values", "last_writer", "last_tick", "seen", "subs",
                                  "disabled", "notify", "motors", "motor_writers", "saw",
                                  "raised", "non_finite", "holds", "finite", "inputs",
                                  "jsonable"};
    PyObject **slots[] = {&e->values, &e->last_writer, &e->last_tick, &e->seen, &e->subs,
                          &e->disabled, &e->notify, &e->motors, &e->motor_writers, &e->saw,
                          &e->raised, &e->non_finite, &e->holds, &e->finite, &e->inputs,
                          &e->jsonable};
    for (size_t k = 0; k < sizeof(names) / sizeof(names[0]); k++) {
        if (!(v = item(spec, names[k]))) return -1;
        *slots[k] = keep(v);
    }
    if (!PyList_Check(e->values) || !PyList_Check(e->last_writer) ||
        !PyList_Check(e->last_tick) || !PyList_Check(e->subs) || !PyList_Check(e->disabled) ||
        !PyList_Check(e->notify) || !PyDict_Check(e->motors) || !PySet_Check(e->motor_writers)) {
        PyErr_SetString(PyExc_TypeError, "memory's lists, notify, motors, motor_writers");
        return -1;
    }
    if (!(v = item(spec, "writes"))) return -1;
    e->writes = keep_or_null(v);
    e->nan = PyFloat_FromDouble(NAN);
    e->t_name = PyUnicode_InternFromString("t");
    if (!(v = item(spec, "body_writer"))) return -1;
    e->body_writer = keep(v);
    e->body_writer_id = PyLong_AsLong(v);
    if (!(v = item(spec, "max_activations"))) return -1;
    e->max_activations = PyLong_AsLong(v);
    if (!(v = item(spec, "sensor_slots")) || !(e->sensor_slots = int_array(v, &e->n_sensors)))
        return -1;
    if (!(v = item(spec, "starters")) || !(e->starters = int_array(v, &e->n_starters)))
        return -1;
    if (!(v = item(spec, "games")) || !(e->games = int_array(v, &e->n_games))) return -1;
    if (!(v = item(spec, "atoms"))) return -1;
    e->n = PyList_Size(v);
    if (e->n < 0) return -1;
    e->atoms = PyMem_Calloc(e->n ? e->n : 1, sizeof(Atom));
    e->fired_at = PyMem_Malloc((e->n ? e->n : 1) * sizeof(long));
    e->queued_at = PyMem_Malloc((e->n ? e->n : 1) * sizeof(long));
    e->pending_at = PyMem_Malloc((e->n ? e->n : 1) * sizeof(long));
    e->pending = PyMem_Malloc((e->n ? e->n : 1) * sizeof(Py_ssize_t));
    e->next_pending = PyMem_Malloc((e->n ? e->n : 1) * sizeof(Py_ssize_t));
    e->queue_cap = 4 * (e->n ? e->n : 1);
    e->queue = PyMem_Malloc(e->queue_cap * sizeof(Py_ssize_t));
    if (!e->atoms || !e->fired_at || !e->queued_at || !e->pending_at || !e->pending ||
        !e->next_pending || !e->queue) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < e->n; i++) {
        e->fired_at[i] = e->queued_at[i] = e->pending_at[i] = -1;
        if (build_atom(&e->atoms[i], PyList_GET_ITEM(v, i)) < 0) return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------ ticking */

static int is_disabled(Engine *e, Py_ssize_t i) {
    return PyList_GET_ITEM(e->disabled, i) == Py_True;
}

/* values[s] = v with its writer and tick, as WorkingMemory.write_slot does */
static int write_slot(Engine *e, Py_ssize_t s, PyObject *v, PyObject *writer, long wid,
                 PyObject *tick) {
    Py_INCREF(v);
    if (PyList_SetItem(e->values, s, v) < 0) return -1;
    PyObject *last = PyList_GET_ITEM(e->last_writer, s);
    if (PyLong_AsLong(last) != wid) {
        PyObject *r = PyObject_CallFunction(e->saw, "OnO", e->seen, s, writer);
        if (!r) return -1;
        Py_DECREF(r);
        Py_INCREF(writer);
        if (PyList_SetItem(e->last_writer, s, writer) < 0) return -1;
    }
    Py_INCREF(tick);
    if (PyList_SetItem(e->last_tick, s, tick) < 0) return -1;
    PyObject *subs = PyList_GET_ITEM(e->subs, s);
    if (subs != Py_None) {
        int any = PyObject_IsTrue(subs);
        if (any < 0) return -1;
        if (any) {
            PyObject *pair = Py_BuildValue("(nO)", s, v);
            if (!pair || PyList_Append(e->notify, pair) < 0) { Py_XDECREF(pair); return -1; }
            Py_DECREF(pair);
        }
    }
    return 0;
}

static int push(Engine *e, Py_ssize_t i) {
    if (e->queue_len == e->queue_cap) {
        Py_ssize_t cap = 2 * e->queue_cap;
        Py_ssize_t *q = PyMem_Realloc(e->queue, cap * sizeof(Py_ssize_t));
        if (!q) { PyErr_NoMemory(); return -1; }
        e->queue = q;
        e->queue_cap = cap;
    }
    e->queue[e->queue_len++] = i;
    return 0;
}

static int finite_value(Engine *e, PyObject *v) {
    if (PyFloat_CheckExact(v)) {
        double d = PyFloat_AS_DOUBLE(v);
        return d - d == 0.0;
    }
    PyObject *r = PyObject_CallOneArg(e->finite, v);
    if (!r) return -1;
    int ok = PyObject_IsTrue(r);
    Py_DECREF(r);
    return ok;
}

/* A fault reported through the Runner (which disables the atom); 0, or -1 if it raised. */
static int report(PyObject *fn, PyObject *a, PyObject *tick, PyObject *x, PyObject *y) {
    PyObject *r = y ? PyObject_CallFunctionObjArgs(fn, a, tick, x, y, NULL)
                    : PyObject_CallFunctionObjArgs(fn, a, tick, x, NULL);
    if (!r) return -1;
    Py_DECREF(r);
    return 0;
}

/* The next (port, value) of a dict (walked in place) or of a list of item pairs. */
static int next_item(PyObject *items, Py_ssize_t *pos, Py_ssize_t *k, PyObject **port,
                     PyObject **v) {
    if (PyDict_CheckExact(items)) return PyDict_Next(items, pos, port, v);
    if (*k >= PyList_GET_SIZE(items)) return 0;
    PyObject *pair = PyList_GET_ITEM(items, (*k)++);
    *port = PyTuple_GET_ITEM(pair, 0);
    *v = PyTuple_GET_ITEM(pair, 1);
    return 1;
}

/* Write one output of atom a (if it is bound to a key): memory, trace, motors, readers. */
static int emit(Engine *e, Atom *a, PyObject *port, PyObject *v, PyObject *tick, long tick_n) {
    Output *o = NULL;
    for (Py_ssize_t j = 0; j < a->n_outputs; j++) {
        int eq = PyObject_RichCompareBool(port, a->outputs[j].port, Py_EQ);
        if (eq < 0) return -1;
        if (eq) { o = &a->outputs[j]; break; }
    }
    if (!o) return 0;
    if (write_slot(e, o->slot, v, a->writer, a->writer_id, tick) < 0) return -1;
    if (e->writes) {
        PyObject *j = PyObject_CallOneArg(e->jsonable, v);
        PyObject *row = j ? PyList_New(3) : NULL;
        if (!row) { Py_XDECREF(j); return -1; }
        PyList_SET_ITEM(row, 0, keep(o->key));
        PyList_SET_ITEM(row, 1, j);
        PyList_SET_ITEM(row, 2, keep(a->id));
        int r = PyList_Append(e->writes, row);
        Py_DECREF(row);
        if (r < 0) return -1;
    }
    if (!a->actor) return 0;
    if (o->motor_key) {
        PyObject *f = PyNumber_Float(v);
        int bad = !f || PyDict_SetItem(e->motors, o->motor_key, f) < 0 ||
                  PySet_Add(e->motor_writers, a->id) < 0;
        Py_XDECREF(f);
        if (bad) return -1;
    }
    for (Py_ssize_t k = 0; k < o->n_readers; k++) {
        Py_ssize_t r = o->readers[k];
        if (is_disabled(e, r)) continue;
        if (e->fired_at[r] == tick_n) {
            if (e->pending_at[r] != tick_n + 1) {
                e->pending_at[r] = tick_n + 1;
                e->next_pending[e->n_next++] = r;
            }
        } else if (e->queued_at[r] != tick_n) {
            if (push(e, r) < 0) return -1;
            e->queued_at[r] = tick_n;
        }
    }
    return 0;
}

/* Fire atom i: -1 error, 0 did not fire, 1 fired with no outputs mapping, 2 fired with one */
static int fire(Engine *e, Py_ssize_t i, PyObject *tick, PyObject *t, long tick_n) {
    Atom *a = &e->atoms[i];
    PyObject *env, *out = NULL;
    int rc = -1;
    if (a->n_inputs < 0) {
        env = PyObject_CallFunctionObjArgs(e->inputs, a->atom, a->learn, NULL);
    } else {
        env = PyDict_New();
        for (Py_ssize_t k = 0; env && k < a->n_inputs; k++) {
            PyObject *v = PyList_GET_ITEM(e->values, a->slots[k]);
            if (PyDict_SetItem(env, a->names[k], v == Py_None ? e->nan : v) < 0) Py_CLEAR(env);
        }
    }
    if (!env) return -1;
    if (a->cond) {
        PyObject *cenv = PyDict_New();
        if (!cenv || PyDict_SetItem(cenv, e->t_name, t) < 0 ||
            (a->regs && PyDict_Update(cenv, a->regs) < 0) || PyDict_Update(cenv, env) < 0) {
            Py_XDECREF(cenv);
            goto done;
        }
        PyObject *c = PyObject_CallOneArg(a->cond, cenv);
        Py_DECREF(cenv);
        if (!c) goto done;
        int holds;
        if (PyFloat_CheckExact(c)) {
            double d = PyFloat_AS_DOUBLE(c);
            holds = d != 0.0 && d == d;
        } else {
            PyObject *h = PyObject_CallOneArg(e->holds, c);
            holds = h ? PyObject_IsTrue(h) : -1;
            Py_XDECREF(h);
        }
        Py_DECREF(c);
        if (holds < 0) goto done;
        if (!holds) { rc = 0; goto done; }
    }
    PyObject *argv[2] = {env, t};
    out = PyObject_Vectorcall(a->step, argv, 2, NULL);
    if (!out) {
        if (!PyErr_ExceptionMatches(PyExc_Exception)) goto done;  /* KeyboardInterrupt... */
        PyObject *type, *value, *tb;
        PyErr_Fetch(&type, &value, &tb);
        PyErr_NormalizeException(&type, &value, &tb);
        if (tb) PyException_SetTraceback(value, tb);
        int r = report(e->raised, a->atom, tick, value, NULL);
        Py_XDECREF(type); Py_XDECREF(value); Py_XDECREF(tb);
        rc = r < 0 ? -1 : 0;
        goto done;
    }
    int truthy = PyObject_IsTrue(out);
    if (truthy < 0) goto done;
    if (truthy) {
        /* a dict is walked in place; another mapping through a list of its items */
        PyObject *items = PyDict_CheckExact(out) ? keep(out) : PyMapping_Items(out);
        if (!items) goto done;
        PyObject *port, *v;
        Py_ssize_t pos = 0, k = 0;
        while (next_item(items, &pos, &k, &port, &v)) {  /* all finite, or none is written */
            int ok = finite_value(e, v);
            if (ok < 0) { Py_DECREF(items); goto done; }
            if (!ok) {
                int r = report(e->non_finite, a->atom, tick, port, v);
                Py_DECREF(items);
                rc = r < 0 ? -1 : 0;
                goto done;
            }
        }
        pos = 0, k = 0;
        while (next_item(items, &pos, &k, &port, &v)) {
            if (emit(e, a, port, v, tick, tick_n) < 0) { Py_DECREF(items); goto done; }
        }
        Py_DECREF(items);
    }
    rc = out == Py_None ? 1 : 2;
done:
    Py_DECREF(env);
    Py_XDECREF(out);
    return rc;
}

static int cmp_index(const void *x, const void *y) {
    Py_ssize_t a = *(const Py_ssize_t *)x, b = *(const Py_ssize_t *)y;
    return (a > b) - (a < b);
}

/* One tick's propagation: a new reference to the id of the atom that ended the trial, or to
 * None; NULL on error. The caller holds memory's lock. */
static PyObject *tick_once(Engine *e, PyObject *tick, PyObject *t, PyObject *readings) {
    long n = PyLong_AsLong(tick);
    PyObject *end = Py_None;
    PyObject *fast = PySequence_Fast(readings, "readings must be a sequence");
    if (!fast) return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != e->n_sensors) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "one reading per sensor slot");
        return NULL;
    }
    for (Py_ssize_t k = 0; k < e->n_sensors; k++) {
        if (write_slot(e, e->sensor_slots[k], PySequence_Fast_GET_ITEM(fast, k), e->body_writer,
                       e->body_writer_id, tick) < 0) {
            Py_DECREF(fast);
            return NULL;
        }
    }
    Py_DECREF(fast);
    e->queue_len = 0;
    if (e->n_pending) {  /* triggered last tick after they had fired: index order */
        qsort(e->pending, e->n_pending, sizeof(Py_ssize_t), cmp_index);
        for (Py_ssize_t k = 0; k < e->n_pending; k++) {
            if (push(e, e->pending[k]) < 0) return NULL;
            e->queued_at[e->pending[k]] = n;
        }
        e->n_pending = 0;
    }
    long budget = e->max_activations;
    for (Py_ssize_t k = 0; k < e->n_starters; k++) {
        Py_ssize_t i = e->starters[k];
        if (is_disabled(e, i) || budget <= 0) continue;
        budget--;
        int rc = fire(e, i, tick, t, n);
        if (rc < 0) return NULL;
        if (rc > 0) {
            e->activations++;
            if (e->atoms[i].ends && rc == 2) end = e->atoms[i].id;
        }
    }
    for (Py_ssize_t head = 0; head < e->queue_len && budget > 0;) {
        Py_ssize_t i = e->queue[head++];
        e->queued_at[i] = -1;
        if (e->fired_at[i] == n || is_disabled(e, i)) continue;
        budget--;
        int rc = fire(e, i, tick, t, n);
        if (rc < 0) return NULL;
        if (rc == 0) continue;
        e->fired_at[i] = n;
        e->activations++;
        if (e->atoms[i].ends && rc == 2) end = e->atoms[i].id;
    }
    memcpy(e->pending, e->next_pending, e->n_next * sizeof(Py_ssize_t));
    e->n_pending = e->n_next;
    e->n_next = 0;
    for (Py_ssize_t k = 0; k < e->n_games; k++) {  /* the games observe memory */
        Py_ssize_t i = e->games[k];
        if (is_disabled(e, i)) continue;
        int rc = fire(e, i, tick, t, n);
        if (rc < 0) return NULL;
        if (e->atoms[i].ends && rc == 2) end = e->atoms[i].id;
    }
    return keep(end);
}

static int call0(PyObject *fn) {
    PyObject *r = PyObject_CallNoArgs(fn);
    if (!r) return -1;
    Py_DECREF(r);
    return 0;
}

/* run(ticks, body, read, lock, notify_subscribers, trace_tick, path_tick, progress)
 *   -> (the last tick, the id of the atom that ended the trial or None)
 * The whole trial loop of tickcode.trial_source: read the sensors, propagate under memory's
 * lock, run the subscribers, send the motor commands, step the body, then the optional
 * bookkeeping (each None when not wanted). */
static PyObject *Engine_run(Engine *e, PyObject *args) {
    Py_ssize_t ticks;
    PyObject *body, *read, *lock, *notify_fn, *trace_tick, *path_tick, *progress;
    if (!PyArg_ParseTuple(args, "nOOOOOOO", &ticks, &body, &read, &lock, &notify_fn,
                          &trace_tick, &path_tick, &progress))
        return NULL;
    PyObject *step = PyObject_GetAttrString(body, "step");
    PyObject *bwrite = PyObject_GetAttrString(body, "write");
    PyObject *acquire = PyObject_GetAttrString(lock, "acquire");
    PyObject *release = PyObject_GetAttrString(lock, "release");
    PyObject *time_name = PyUnicode_InternFromString("time");
    PyObject *fifty = PyLong_FromLong(50);
    PyObject *end = NULL, *result = NULL;
    Py_ssize_t tick = 0;
    if (!step || !bwrite || !acquire || !release || !time_name || !fifty) goto fail;
    for (tick = 0; tick < ticks; tick++) {
        PyObject *tick_obj = PyLong_FromSsize_t(tick);
        PyObject *t = tick_obj ? PyObject_GetAttr(body, time_name) : NULL;
        PyObject *readings = t ? PyObject_CallNoArgs(read) : NULL;
        if (!readings || call0(acquire) < 0) {
            Py_XDECREF(tick_obj); Py_XDECREF(t); Py_XDECREF(readings);
            goto fail;
        }
        Py_XDECREF(end);
        end = tick_once(e, tick_obj, t, readings);
        if (call0(release) < 0) Py_CLEAR(end);
        int ok = end != NULL;
        if (ok && PyList_GET_SIZE(e->notify)) {
            PyObject *r = PyObject_CallOneArg(notify_fn, e->notify);
            ok = r && PyList_SetSlice(e->notify, 0, PyList_GET_SIZE(e->notify), NULL) == 0;
            Py_XDECREF(r);
        }
        if (ok && PyDict_GET_SIZE(e->motors)) {
            PyObject *r = PyObject_CallOneArg(bwrite, e->motors);
            ok = r != NULL;
            Py_XDECREF(r);
            PyDict_Clear(e->motors);
        }
        ok = ok && call0(step) == 0;
        if (ok && path_tick != Py_None) ok = call0(path_tick) == 0;
        if (ok && trace_tick != Py_None) {
            PyObject *r = PyObject_CallFunctionObjArgs(trace_tick, tick_obj, t, readings, NULL);
            ok = r && (!e->writes ||
                       PyList_SetSlice(e->writes, 0, PyList_GET_SIZE(e->writes), NULL) == 0);
            Py_XDECREF(r);
        }
        if (ok && progress != Py_None && tick % 50 == 49) {
            PyObject *r = PyObject_CallOneArg(progress, fifty);
            ok = r != NULL;
            Py_XDECREF(r);
        }
        Py_DECREF(tick_obj); Py_DECREF(t); Py_DECREF(readings);
        if (!ok) goto fail;
        if (end != Py_None) break;
    }
    if (tick == ticks && ticks > 0) tick = ticks - 1;  /* as Python's for loop leaves it */
    if (ticks <= 0) tick = 0;
    result = Py_BuildValue("(nO)", tick, end ? end : Py_None);
fail:
    Py_XDECREF(end); Py_XDECREF(step); Py_XDECREF(bwrite); Py_XDECREF(acquire);
    Py_XDECREF(release); Py_XDECREF(time_name); Py_XDECREF(fifty);
    return result;
}

static PyObject *Engine_get_activations(Engine *e, void *closure) {
    return PyLong_FromLong(e->activations);
}

static PyMethodDef Engine_methods[] = {
    {"run", (PyCFunction)Engine_run, METH_VARARGS,
     "run(ticks, body, read, lock, notify_subscribers, trace_tick, path_tick, progress) -> "
     "(the last tick, the id of the atom that ended the trial or None)"},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef Engine_getset[] = {
    {"activations", (getter)Engine_get_activations, NULL, "actor atoms fired so far", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject EngineType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "molc.interpreter._engine.Engine",
    .tp_basicsize = sizeof(Engine),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The propagation engine of one trial (see molc.interpreter.tickcode).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Engine_init,
    .tp_dealloc = (destructor)Engine_dealloc,
    .tp_methods = Engine_methods,
    .tp_getset = Engine_getset,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_engine",
                                    "The tick engine of molc's interpreter, in C.", -1, NULL};

PyMODINIT_FUNC PyInit__engine(void) {
    if (PyType_Ready(&EngineType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&EngineType);
    if (PyModule_AddObject(m, "Engine", (PyObject *)&EngineType) < 0) {
        Py_DECREF(&EngineType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
