<?xml version="1.0" encoding="utf-8"?>
<!--
  Sponza atrium (66,454 triangles), two point lights: the paper's Table 1 scene.

  Tests large open regions (blotches, max_radius), many small concave details
  (corners, column flutes: min_radius and the record count) and light that
  reaches the galleries only indirectly.
  Model: Sponza Atrium by Marko Dabrovic; UVs and crack fixes by Kenzie Lamar
  (Vicarious Visions); see meshes/sponza_copyright.txt. Face normals are used
  (some smooth normals of the pillars face away from the camera).
-->
<scene version="3.0.0">
    <default name="res" value="512"/>
    <default name="spp" value="4"/>
    <default name="accuracy" value="0.1"/>
    <default name="emitter_samples" value="1"/>

    <integrator type="radiance_cache_splat">
        <float name="accuracy" value="$accuracy"/>
        <integer name="emitter_samples" value="$emitter_samples"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="70"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="200"/>
        <transform name="to_world">
            <lookat origin="-12, 2, 0" target="10, 5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <shape type="ply">
        <string name="filename" value="meshes/sponza.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.7, 0.66, 0.6"/>
            </bsdf>
        </bsdf>
    </shape>

    <emitter type="point">
        <point name="position" x="-8" y="9" z="0"/>
        <rgb name="intensity" value="150, 140, 120"/>
    </emitter>
    <emitter type="point">
        <point name="position" x="8" y="4" z="2"/>
        <rgb name="intensity" value="60, 65, 75"/>
    </emitter>
</scene>
