<?xml version="1.0" encoding="utf-8"?>
<!--
  Glossy Cornell box (the paper's Fig. 8c): the Cornell box of cornell_box.xml
  with its walls subdivided (10 x 10 quads each, 1,026 triangles in all, as the
  paper's scene has about 1K; meshes written by tools/make_cornell_glossy.py)
  and a Phong-20 back wall (needs `import mi_splat`, which registers `phong`).
  Tests view-dependent indirect light: radiance records with hemispherical
  harmonics on the back wall, irradiance records everywhere else.
-->
<scene version="3.0.0">
    <default name="res" value="512"/>
    <default name="spp" value="4"/>
    <default name="accuracy" value="0.15"/>
    <default name="radiance_accuracy" value="0.2"/>
    <default name="emitter_samples" value="1"/>

    <integrator type="radiance_cache_splat">
        <float name="accuracy" value="$accuracy"/>
        <float name="radiance_accuracy" value="$radiance_accuracy"/>
        <integer name="emitter_samples" value="$emitter_samples"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="smaller"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100"/>
        <transform name="to_world">
            <matrix value="-1 0 0 0 0 1 0 0 0 0 -1 3.9 0 0 0 1"/>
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

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
    </bsdf>
    <!-- The paper's back wall: Phong, exponent 20 (the phong plugin of mi_splat).
         Its diffuse part gets irradiance records, its glossy lobe radiance
         records (HSH order chosen by hsh_order='auto'). -->
    <bsdf type="phong" id="glossy">
        <float name="exponent" value="20"/>
        <rgb name="diffuse_reflectance" value="0.44, 0.35, 0.33"/>
        <rgb name="specular_reflectance" value="0.5, 0.5, 0.5"/>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/>
    </bsdf>
    <bsdf type="diffuse" id="green">
        <rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/>
    </bsdf>

    <shape type="obj" id="floor">
        <string name="filename" value="meshes/cornell_floor.obj"/>
        <ref id="white"/>
    </shape>

    <shape type="obj" id="ceiling">
        <string name="filename" value="meshes/cornell_ceiling.obj"/>
        <ref id="white"/>
    </shape>

    <shape type="obj" id="back">
        <string name="filename" value="meshes/cornell_back.obj"/>
        <ref id="glossy"/>
    </shape>

    <shape type="obj" id="green-wall">
        <string name="filename" value="meshes/cornell_green.obj"/>
        <ref id="green"/>
    </shape>

    <shape type="obj" id="red-wall">
        <string name="filename" value="meshes/cornell_red.obj"/>
        <ref id="red"/>
    </shape>

    <shape type="cube" id="small-box">
        <transform name="to_world">
            <matrix value="0.2868915 0 -0.08771151 0.335 0 0.3 0 -0.7 0.08771151 0 0.2868915 0.38 0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>

    <shape type="cube" id="large-box">
        <transform name="to_world">
            <matrix value="0.2849098 0 0.09394914 -0.33 0 0.61 0 -0.4 -0.09394914 0 0.2849098 -0.28 0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>

    <shape type="rectangle" id="light">
        <transform name="to_world">
            <matrix value="0.23 0 0 0 0 0 -0.19 0.99 0 0.19 0 0.01 0 0 0 1"/>
        </transform>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="18.387, 13.9873, 6.75357"/>
        </emitter>
    </shape>
</scene>
