<?xml version="1.0" encoding="utf-8"?>
<!--
  Sibenik cathedral (75,284 triangles), inside view, two point lights: the
  paper's Table 1 scene.

  Tests a closed interior where most of the image is lit indirectly: long
  naves (large R), pews and columns (small R, many records), light leaking
  through thin geometry.
  Model: Sibenik Cathedral by Marko Dabrovic, holes corrected by Kenzie Lamar
  (Vicarious Visions); see meshes/sibenik_copyright.txt. Face normals are used
  (smoothed normals bleed across hard edges).
-->
<scene version="3.0.0">
    <default name="res" value="512"/>
    <default name="spp" value="4"/>
    <default name="accuracy" value="0.15"/>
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
            <lookat origin="-16, -12.5, 0" target="10, -10, 0" up="0, 1, 0"/>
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
        <string name="filename" value="meshes/sibenik.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.7, 0.68, 0.62"/>
            </bsdf>
        </bsdf>
    </shape>

    <emitter type="point">
        <point name="position" x="-6" y="-8" z="0"/>
        <rgb name="intensity" value="150, 140, 120"/>
    </emitter>
    <emitter type="point">
        <point name="position" x="8" y="-6" z="0"/>
        <rgb name="intensity" value="150, 140, 120"/>
    </emitter>
</scene>
