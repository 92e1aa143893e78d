// Arrays out to Python, made with NumPy's C API, for every part of the core: nanobind's own export
// (through the buffer protocol) costs about 1 µs per array, more than a step's kinematics.
// module.cpp imports NumPy's API table once (IKT_CORE_MODULE); every other file shares it.
#pragma once

#include <nanobind/nanobind.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#define PY_ARRAY_UNIQUE_SYMBOL ikt_core_ARRAY_API
#ifndef IKT_CORE_MODULE
#define NO_IMPORT_ARRAY
#endif
#include <numpy/arrayobject.h>

#include <cstring>

namespace ikt {

/// A NumPy copy of a contiguous vector (matrix = false), or of a block of whole rows of a row-major
/// matrix (matrix = true; C order, as NumPy's default).
template <typename Dense>
nanobind::object to_numpy(const Dense& a, bool matrix) {
  npy_intp shape[2] = {static_cast<npy_intp>(a.rows()), static_cast<npy_intp>(a.cols())};
  PyObject* array = PyArray_SimpleNew(matrix ? 2 : 1, shape, NPY_DOUBLE);
  if (!array) throw nanobind::python_error();
  if (a.size()) std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(array)), a.data(), sizeof(double) * a.size());
  return nanobind::steal(array);
}

}  // namespace ikt
