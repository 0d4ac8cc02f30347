<?xml version="1.0" encoding="utf-8"?>
<!--
  Sponza atrium (66,454 triangles) lit only by a sky environment map through
  its open roof: the stand-in for the paper's environment-lit Castle.

  Tests environment lighting end to end: the map's smooth sky goes through
  the cache (record rays that escape through the roof gather it), its sun
  (the texels over 20x the map's mean, 62% of its power) is split off and
  sampled per pixel. The sky map was baked from Mitsuba's sunsky emitter
  (envmaps/sunsky_generated_1k.exr, y-up).
  Model: Sponza Atrium by Marko Dabrovic; UVs and crack fixes by Kenzie Lamar
  (Vicarious Visions); see meshes/sponza_copyright.txt. Face normals are used
  (some smooth normals of the pillars face away from the camera).
-->
<scene version="3.0.0">
    <default name="res" value="512"/>
    <default name="spp" value="4"/>
    <default name="accuracy" value="0.1"/>
    <default name="emitter_samples" value="1"/>
    <default name="sky_scale" value="4.0"/>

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

    <emitter type="envmap">
        <string name="filename" value="envmaps/sunsky_generated_1k.exr"/>
        <float name="scale" value="$sky_scale"/>
    </emitter>
</scene>
