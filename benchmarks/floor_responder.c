/*
 * Copyright 2026 The ballscrew_thermal authors
 *
 * Licensed under the Apache License, Version 2.0 (the "License");
 * you may not use this file except in compliance with the License.
 * You may obtain a copy of the License at
 *
 *     http://www.apache.org/licenses/LICENSE-2.0
 *
 * Unless required by applicable law or agreed to in writing, software
 * distributed under the License is distributed on an "AS IS" BASIS,
 * WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
 * See the License for the specific language governing permissions and
 * limitations under the License.
 */

/*
 * The compiled floor of `python -m benchmarks.node --executor compiled`.
 *
 * Not part of the model: a benchmark instrument. It answers every message of
 * an rclpy subscription with a constant std_msgs/Float64, in C, from the
 * middleware's own thread (rcl's on-new-message callback: no wait set, no
 * Python), so the bench can measure what answering JointState at 100 Hz
 * costs a process before any Python runs. bench.py compiles it against the
 * rcl headers of the running ROS install and loads it after rclpy, whose
 * libraries then resolve its rcl symbols.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdint.h>
#include <string.h>

#include <rcl/error_handling.h>
#include <rcl/publisher.h>
#include <rcl/subscription.h>
#include <rmw/serialized_message.h>

#define SLOTS 16

typedef struct
{
  rcl_subscription_t * subscription;
  rcl_publisher_t * publisher;  /* NULL: take and drop */
  rcl_serialized_message_t in;
  rcl_serialized_message_t out;
} slot_t;

static slot_t slots[SLOTS];
static long taken;

static void on_new_message(const void * user_data, size_t count)
{
  slot_t * slot = (slot_t *)user_data;
  rmw_message_info_t info;
  (void)count;
  while (rcl_take_serialized_message(slot->subscription, &slot->in, &info, NULL) ==
    RCL_RET_OK)
  {
    __atomic_add_fetch(&taken, 1, __ATOMIC_RELAXED);
    if (slot->publisher != NULL) {
      (void)!rcl_publish_serialized_message(slot->publisher, &slot->out, NULL);
    }
  }
}

static PyObject * rcl_failure(const char * what)
{
  PyErr_Format(PyExc_RuntimeError, "%s: %s", what, rcutils_get_error_string().str);
  rcutils_reset_error();
  return NULL;
}

static PyObject * attach(PyObject * self, PyObject * args)
{
  unsigned long long subscription, publisher = 0;
  double value = 0.0;
  (void)self;
  if (!PyArg_ParseTuple(args, "K|Kd", &subscription, &publisher, &value)) {
    return NULL;
  }
  slot_t * slot = NULL;
  for (int k = 0; k < SLOTS && slot == NULL; ++k) {
    if (slots[k].subscription == NULL) {
      slot = &slots[k];
    }
  }
  if (slot == NULL) {
    return PyErr_Format(PyExc_RuntimeError, "more than %d subscriptions", SLOTS);
  }
  rcl_allocator_t allocator = rcl_get_default_allocator();
  slot->in = rmw_get_zero_initialized_serialized_message();
  slot->out = rmw_get_zero_initialized_serialized_message();
  if (rmw_serialized_message_init(&slot->in, 256, &allocator) != RMW_RET_OK ||
    rmw_serialized_message_init(&slot->out, 12, &allocator) != RMW_RET_OK)
  {
    return rcl_failure("serialized message");
  }
  /* std_msgs/Float64 in CDR: encapsulation CDR_LE (00 01 00 00), then the double */
  const uint8_t head[4] = {0, 1, 0, 0};
  memcpy(slot->out.buffer, head, 4);
  memcpy(slot->out.buffer + 4, &value, 8);
  slot->out.buffer_length = 12;
  slot->subscription = (rcl_subscription_t *)(uintptr_t)subscription;
  slot->publisher = (rcl_publisher_t *)(uintptr_t)publisher;
  if (rcl_subscription_set_on_new_message_callback(slot->subscription, on_new_message, slot) !=
    RCL_RET_OK)
  {
    slot->subscription = NULL;
    return rcl_failure("on-new-message callback");
  }
  Py_RETURN_NONE;
}

static PyObject * detach_all(PyObject * self, PyObject * args)
{
  (void)self;
  (void)args;
  for (int k = 0; k < SLOTS; ++k) {
    slot_t * slot = &slots[k];
    if (slot->subscription == NULL) {
      continue;
    }
    /* returns once no callback runs (rmw takes the listener's lock) */
    (void)!rcl_subscription_set_on_new_message_callback(slot->subscription, NULL, NULL);
    (void)!rmw_serialized_message_fini(&slot->in);
    (void)!rmw_serialized_message_fini(&slot->out);
    slot->subscription = NULL;
  }
  return PyLong_FromLong(__atomic_load_n(&taken, __ATOMIC_RELAXED));
}

static PyMethodDef methods[] = {
  {"attach", attach, METH_VARARGS,
    "attach(subscription_pointer, publisher_pointer=0, value=0.0): answer each message of "
    "the subscription with Float64(value) on the publisher (0: take and drop)."},
  {"detach_all", detach_all, METH_NOARGS,
    "Remove every callback; return the number of messages taken."},
  {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
  PyModuleDef_HEAD_INIT, "floor_responder", "Compiled floor of benchmarks.node.", -1, methods,
  NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit_floor_responder(void)
{
  return PyModule_Create(&module);
}
