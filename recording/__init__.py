"""Recording runs to Rerun: schema, writer, 3D scene, blueprint, reader, snapshot."""
