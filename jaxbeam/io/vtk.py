"""VTK export of rod states: XML PolyData (``.vtp``) polylines with the material frame vectors
``d1, d2, d3`` (columns of R) and velocities as point data, and ``.pvd`` time series for ParaView.

Written directly with NumPy rather than through meshio: meshio writes ``.vtu`` unstructured grids
but neither ``.vtp`` polylines nor ``.pvd`` collections (its time series are XDMF + HDF5), so it
would replace only the few lines of :func:`write_vtp` and add a dependency."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_vtp", "write_pvd", "results_to_vtk"]


def _arr(name, a, ncomp):
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    body = " ".join(repr(float(x)) for x in a)
    return (f'        <DataArray type="Float64" Name="{name}" NumberOfComponents="{ncomp}" format="ascii">\n'
            f"          {body}\n        </DataArray>\n")


def write_vtp(path, phi, R=None, v=None, omega=None, radius=None) -> Path:
    """One rod state as a ``.vtp`` polyline: points ``phi`` (N+1, 3); point data ``d1, d2, d3``
    (material frame, from ``R`` (N+1, 3, 3)), ``v``, ``omega`` and ``radius`` when given."""
    phi = np.asarray(phi, dtype=np.float64)
    n = phi.shape[0]
    pdata = ""
    if R is not None:
        R = np.asarray(R, dtype=np.float64)
        for i in range(3):
            pdata += _arr(f"d{i + 1}", R[:, :, i], 3)
    if v is not None:
        pdata += _arr("v", v, 3)
    if omega is not None:
        pdata += _arr("omega", omega, 3)
    if radius is not None:
        pdata += _arr("radius", np.broadcast_to(np.asarray(radius, float), (n,)), 1)
    conn = " ".join(str(i) for i in range(n))
    text = f"""<?xml version="1.0"?>
<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">
  <PolyData>
    <Piece NumberOfPoints="{n}" NumberOfVerts="0" NumberOfLines="1" NumberOfStrips="0" NumberOfPolys="0">
      <Points>
{_arr("Points", phi, 3)}      </Points>
      <PointData{' Vectors="d1"' if R is not None else ''}>
{pdata}      </PointData>
      <Lines>
        <DataArray type="Int64" Name="connectivity" format="ascii">
          {conn}
        </DataArray>
        <DataArray type="Int64" Name="offsets" format="ascii">
          {n}
        </DataArray>
      </Lines>
    </Piece>
  </PolyData>
</VTKFile>
"""
    p = Path(path)
    p.write_text(text)
    return p


def write_pvd(path, times, files) -> Path:
    """A ParaView collection: ``files`` (paths, relative to the .pvd's folder) at ``times``."""
    p = Path(path)
    rows = "\n".join(f'    <DataSet timestep="{float(t)!r}" group="" part="0" file="{Path(f).name}"/>' for t, f in zip(times, files))
    p.write_text(f'<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n')
    return p


def results_to_vtk(results, folder, every=1, stem="rod") -> Path:
    """Every ``every``-th save of a results file (path or :class:`~jaxbeam.io.results.Results`) as
    ``folder/stem_XXXXX.vtp`` plus ``folder/stem.pvd``; returns the .pvd path."""
    from .results import Results, load_results

    r = results if isinstance(results, Results) else load_results(results)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    idx = list(range(0, len(r.ts), every))
    if idx[-1] != len(r.ts) - 1:
        idx.append(len(r.ts) - 1)
    files = [write_vtp(folder / f"{stem}_{i:05d}.vtp", r["phi"][i], r["R"][i], r["v"][i], r["omega"][i]) for i in idx]
    return write_pvd(folder / f"{stem}.pvd", r.ts[idx], files)
