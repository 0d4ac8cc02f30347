<?xml version="1.0" encoding="utf-8"?>
<!--
  Sponza atrium (66,454 triangles) under a sun and a sky: a directional sun
  (irradiance 100) and a uniform sky (constant radiance 2), grey Lambertian
  walls (albedo 0.5), flat normals.

  Tests light routing: the sun is a delta light (one exact shadow ray per
  sample, no light-selection noise); the sky goes through the cache (the
  records' hemisphere rays that escape through the open roof bring its
  radiance), so its shadows, at the column bases and under the arcades, come
  from the records and their gradients.
  Model: Sponza Atrium by Marko Dabrovic; UVs and crack fixes by Kenzie Lamar
  (Vicarious Visions); see meshes/sponza_copyright.txt.
-->
<scene version="3.0.0">
    <default name="res" value="512"/>
    <default name="spp" value="4"/>
    <default name="accuracy" value="0.1"/>
    <default name="sky" value="2.0"/>
    <default name="sun" value="100"/>

    <integrator type="radiance_cache_splat">
        <float name="accuracy" value="$accuracy"/>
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
                <rgb name="reflectance" value="0.5"/>
            </bsdf>
        </bsdf>
    </shape>

    <!-- The sun at 72 degrees elevation: a sunlit strip of floor, column shadows -->
    <emitter type="directional">
        <vector name="direction" x="-0.1" y="-0.95" z="-0.3"/>
        <rgb name="irradiance" value="$sun"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="$sky"/>
    </emitter>
</scene>
