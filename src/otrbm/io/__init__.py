"""Reading and writing labelled meshes: VTU/VTK, Gmsh .msh v4, openCARP, and meshio/pyvista objects.

``read_mesh(path, labels=None)`` and ``write_mesh(mesh, path)`` dispatch on the file
extension. ``labels`` maps the file's own tag numbers or names onto canonical
names (see :func:`otrbm.mesh.tags.parse_label_map`).
"""
